"""planning: FCL collision scenes of world models, robots, OMPL planning, benchmarks, previews."""
