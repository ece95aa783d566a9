"""shadowwing service: the daemon's edges (config, Zenoh in, MAVLink out) and the CLI."""
