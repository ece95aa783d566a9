"""The demo's Zenoh router, which the simulator, the daemon and any outside peer connect to,
and what it hears on the way: the daemon's status (for the progress line) and the tracks."""

from __future__ import annotations

import json
import threading
from typing import Any


class Hub:
    """The Zenoh router of the flight, with a status subscriber for the progress line."""

    def __init__(self, config_file: str | None, port: int) -> None:
        import zenoh

        from wire.telemetry import status_key, track_key

        if config_file:
            conf = zenoh.Config.from_file(config_file)
            conf.insert_json5("mode", '"router"')
            listen = json.loads(conf.get_json("listen/endpoints") or "[]")
            if not listen:
                raise ValueError(f"{config_file}: listen/endpoints must name the endpoint "
                                 f"peers connect to")
        else:
            listen = [f"tcp/127.0.0.1:{port}"]
            conf = zenoh.Config.from_json5(json.dumps({
                "mode": "router", "listen": {"endpoints": listen},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
        self.connect = [e.replace("0.0.0.0", "127.0.0.1") for e in listen]
        self.session = zenoh.open(conf)
        self.status: dict[str, Any] = {}
        self.status_count = 0
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(status_key("monitor-1"), self._on_status)
        self.tracks_seen = 0  # what the router saw on the track key (diagnoses a link)
        self._tracks = self.session.declare_subscriber(track_key("target-1"),
                                                       self._on_track)

    def _on_track(self, _sample) -> None:
        with self._lock:
            self.tracks_seen += 1

    def _on_status(self, sample) -> None:
        try:
            doc = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.status = doc
            self.status_count += 1

    def latest(self) -> dict[str, Any]:
        with self._lock:
            return dict(self.status)

    def close(self) -> None:
        try:
            self._sub.undeclare()
            self._tracks.undeclare()
        finally:
            self.session.close()
