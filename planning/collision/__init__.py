"""planning.collision: collision checking of robots against world representations."""
