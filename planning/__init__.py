"""planning: FCL collision scenes of world models, robots, OMPL planning, benchmarks, previews.

Owns everything that moves a robot through a world model: the numba kernels
(:mod:`planning.kernels`), robots (:mod:`planning.robots`), the collision checkers behind the
``Checker`` protocol (:mod:`planning.collision`), OMPL planning and path validation
(:mod:`planning.planner`, :mod:`planning.validate`), the benchmark (:mod:`planning.bench`),
previews (:mod:`planning.preview`) and their sub-commands (:mod:`planning.commands`). It
imports ``worldmodel`` (never the other way round); each sub-package's docstring says what
it may import.
"""
