"""The MAVLink edge's former module name, kept for its importers: see service.daemon.mavlink."""

from service.daemon.mavlink import Ack, MavlinkIO, MavlinkIOError

__all__ = ["Ack", "MavlinkIO", "MavlinkIOError"]
