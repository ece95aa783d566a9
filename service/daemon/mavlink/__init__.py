"""The daemon's MAVLink edge, the only daemon code that imports pymavlink. ``MavlinkIO``
(io.py) is the handle the daemon holds; link.py keeps the connection to the autopilot,
decode.py turns its frames into a VehicleState, encode.py turns typed commands into
frames per flavour, and service.daemon.command_gate checks each command before it goes."""

from service.daemon.mavlink.decode import Ack
from service.daemon.mavlink.io import MavlinkIO
from service.daemon.mavlink.link import MavlinkIOError

__all__ = ["Ack", "MavlinkIO", "MavlinkIOError"]
