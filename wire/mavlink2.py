"""MAVLink 2 connections for the daemon's and the simulator's MAVLink edges.

Each connection gets its own v20 protocol object, not pymavlink's process-wide switch
(docs/design.md, *MAVLink 2 without the environment switch*)."""

from __future__ import annotations

from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

DIALECT = "ardupilotmega"
BAD_PREFIX = "Bad prefix"  # pymavlink's reason for bytes before a start marker
BAD_HEADER = "Bad header"
MAX_PLAUSIBLE_MSG_ID = 1 << 16


class RescanningMAVLink(mavlink.MAVLink):
    """The v20 protocol object with a parser that resynchronises inside a rejected frame.

    pymavlink's robust parser (2.4.50, ``MAVLink.__parse_char_legacy``) reads a frame's
    length from the byte after a start marker and, when the CRC, the flags or the signature
    do not check out, drops the whole frame: a stray 0xFD or 0xFE in line noise swallows up
    to 280 bytes of the good frames behind it, and the parser first waits for all of them.
    The C library's parser (ArduPilot's, PX4's) does the same. Here
    - a start whose header cannot be a frame (unknown incompatibility flags, a payload
      longer than its message's, a MAVLink 1 id outside the dialect, a MAVLink 2 id of
      2^16 or more) is dropped at once, one byte, without waiting for the length it
      claims; a MAVLink 2 id outside the dialect but below 2^16 is passed on as pymavlink
      does (UNKNOWN_<id>, no CRC to check it by);
    - a frame rejected whole (CRC, signature) gives back all its bytes but the first, and
      the scan goes on from there, so frames hidden behind a false start are still read.
    The CRC (with CRC_EXTRA) still decides what is a frame.

    Through the simulator's ``mavlink-corrupt`` fault it reads about 90 % of the frames
    where pymavlink's parser reads about 75 % (docs/bench.md; tests/loopback/test_mavlink2.py).
    """

    def _plausible_header(self, i: int) -> bool:
        buf = self.buf
        v2 = buf[i] == mavlink.PROTOCOL_MARKER_V2
        if v2:
            if buf[i + 2] & ~mavlink.MAVLINK_IFLAG_SIGNED:
                return False
            msg_id = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
        else:
            msg_id = buf[i + 5]
        cls = mavlink.mavlink_map.get(msg_id)
        if cls is None:
            # an unknown MAVLink 2 id below 2^16 may be a newer message, passed on unchecked
            # as pymavlink does (UNKNOWN_<id>); newer messages are never MAVLink 1 frames,
            # so an unknown id there is line noise.
            return v2 and msg_id < MAX_PLAUSIBLE_MSG_ID
        return buf[i + 1] <= cls.unpacker.size

    def _MAVLink__parse_char_legacy(self):  # the base class's name-mangled parser
        start = self.buf_index
        if self.robust_parsing and self.buf_len() >= 1:
            marker = self.buf[start]
            if marker in (mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2):
                header_len = (mavlink.HEADER_LEN_V2 if marker == mavlink.PROTOCOL_MARKER_V2
                              else mavlink.HEADER_LEN_V1)
                if self.buf_len() < header_len:
                    return None
                if not self._plausible_header(start):
                    self.buf_index = start + 1
                    self.expected_length = mavlink.HEADER_LEN_V1 + 2
                    self.total_receive_errors += 1
                    return mavlink.MAVLink_bad_data(self.buf[start:start + 1], BAD_HEADER)
        msg = super()._MAVLink__parse_char_legacy()
        if (msg is not None and self.robust_parsing and msg.get_type() == "BAD_DATA"
                and self.buf_index - start > 1
                and getattr(msg, "reason", "") not in (BAD_PREFIX, BAD_HEADER)):
            self.buf_index = start + 1  # a prefix scan follows from the next byte
        return msg


def connect(device: str, *, rescan: bool = False, **kwargs: Any) -> mavutil.mavfile:
    """``mavutil.mavlink_connection(device, **kwargs)`` speaking MAVLink 2 (ardupilotmega).

    ``dialect`` is not accepted (it would call ``mavutil.set_dialect``); signing is set
    up on the returned connection as usual (``conn.setup_signing``). ``rescan`` parses
    with :class:`RescanningMAVLink` (the daemon's side); the simulator parses as the
    autopilots do."""
    if "dialect" in kwargs:
        raise TypeError("wire.mavlink2.connect: the dialect is fixed (ardupilotmega, v2)")
    conn = mavutil.mavlink_connection(device, **kwargs)
    protocol = RescanningMAVLink if rescan else mavlink.MAVLink
    conn.mav = protocol(conn, srcSystem=conn.source_system, srcComponent=conn.source_component)
    conn.mav.robust_parsing = conn.robust_parsing
    conn.WIRE_PROTOCOL_VERSION = mavlink.WIRE_PROTOCOL_VERSION
    return conn
