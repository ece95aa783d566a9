"""Build a Zenoh session config: from a JSON5 file, or explicit endpoints on loopback.

Without a file: a peer with scouting and gossip off (docs/formats.md, *Zenoh session
configs*)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import zenoh

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"

Endpoints = str | Sequence[str] | None


def _as_list(endpoints: Endpoints) -> list[str] | None:
    if endpoints is None:
        return None
    items = [endpoints] if isinstance(endpoints, str) else list(endpoints)
    out = [e.strip() for item in items for e in item.split(",") if e.strip()]
    for e in out:
        if "/" not in e:
            raise ValueError(f"zenoh endpoint {e!r} must look like tcp/127.0.0.1:7447")
    return out


def make_config(config_file: str | Path | None = None, listen: Endpoints = None,
                connect: Endpoints = None) -> zenoh.Config:
    """A ``zenoh.Config``; ``listen``/``connect`` are endpoints (a list or comma-separated).

    Raises ``zenoh.ZError`` for an invalid file or key and ``ValueError`` for a
    malformed endpoint.
    """
    listen_list, connect_list = _as_list(listen), _as_list(connect)
    if config_file is not None:
        config = zenoh.Config.from_file(str(config_file))
        if listen_list is not None:
            config.insert_json5("listen/endpoints", json.dumps(listen_list))
        if connect_list is not None:
            config.insert_json5("connect/endpoints", json.dumps(connect_list))
        return config
    if listen_list is None:
        listen_list = [] if connect_list else [DEFAULT_LISTEN]
    base = {
        "mode": "peer",
        "listen": {"endpoints": listen_list},
        "connect": {"endpoints": connect_list or []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    return zenoh.Config.from_json5(json.dumps(base))
