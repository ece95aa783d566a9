"""shadowwing wire: the formats both the daemon and the simulator speak.

Track and telemetry schemas and codecs, Zenoh config helpers, geodesy about a home, mode
numbers and MAVLink 2 links; it imports neither ``service`` nor ``sim_bridge``."""
