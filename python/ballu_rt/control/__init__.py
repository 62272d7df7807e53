"""Controllers: they turn observations into knee commands (0 = relaxed/straight, 1 = bent) per leg."""
