"""shadowwing sim_bridge: the stand-in world (plant, autopilot on MAVLink, target on Zenoh)."""
