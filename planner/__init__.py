"""shadowwing planner: pure computation (no I/O). Paper frame: x east, y north, z up, metres."""
