"""``shadowwing dashboard``: a Zenoh subscriber and a small aiohttp server for one
live page (docs/dashboard.md)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from service.dashboard.state import DashboardSettings, FleetState
from service.extras import MissingExtra
from wire.telemetry import KEY_ROOT, config_key

try:
    from aiohttp import web
except ImportError as exc:  # a flight computer's install goes without the dashboard
    raise MissingExtra.of("aiohttp", "dashboard") from exc

log = logging.getLogger("shadowwing.dashboard")

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
_ASSETS = {"app.js": "application/javascript", "style.css": "text/css",
           "index.html": "text/html"}


@dataclass(frozen=True)
class GatewaySettings:
    host: str = "127.0.0.1"
    port: int = 8080
    push_period_s: float = 0.5
    config_retry_s: float = 3.0
    config_refresh_s: float = 30.0
    vehicle: str | None = None  # preselected on the page (None: all)

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0..65535, got {self.port}")
        if not self.push_period_s > 0:
            raise ValueError(f"push_period_s must be > 0, got {self.push_period_s}")


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) -> (host, port); ValueError otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"--listen expects HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"--listen port must be a number, got {port!r}") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"--listen port must be 0..65535, got {number}")
    return host.strip("[]"), number


def asset(name: str) -> bytes:
    return resources.files("service.dashboard").joinpath("assets", name).read_bytes()


class ZenohFeed:
    """The Zenoh side: one subscriber on ``shadowwing/**`` and config queries."""

    def __init__(self, zenoh_config: Any, state: FleetState) -> None:
        self._config = zenoh_config
        self.state = state
        self.session = None
        self._sub = None
        self._lock = threading.Lock()
        self._asked: dict[str, float] = {}

    def start(self) -> None:
        import zenoh

        self.session = zenoh.open(self._config)
        self._sub = self.session.declare_subscriber(f"{KEY_ROOT}/**", self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            self.state.ingest(str(sample.key_expr), sample.payload.to_bytes())
        except Exception:  # noqa: BLE001 - a callback must never raise into zenoh
            log.exception("dashboard: sample not ingested")

    def query_configs(self, settings: GatewaySettings) -> None:
        """Ask every known vehicle without a fresh config (non-blocking: replies come on
        zenoh's threads)."""
        if self.session is None:
            return
        now = time.monotonic()
        wall = self.state.clock()
        for vid in self.state.vehicle_ids():
            if not self.state.needs_config(vid, wall, settings.config_retry_s,
                                           settings.config_refresh_s):
                continue
            if now - self._asked.get(vid, -1e9) < settings.config_retry_s:
                continue
            self._asked[vid] = now
            try:
                self.session.get(config_key(vid), lambda reply, vid=vid: self._on_reply(vid,
                                                                                        reply),
                                 timeout=2.0)
            except Exception as exc:  # noqa: BLE001
                log.warning("dashboard: config query for %s failed: %s", vid, exc)

    def _on_reply(self, vid: str, reply: Any) -> None:
        try:
            if reply.ok is not None:
                self.state.ingest_config(vid, reply.ok.payload.to_bytes())
            else:
                self.state.ingest_config(vid, None, reply.err.payload.to_bytes()
                                         .decode("utf-8", "replace"))
        except Exception:  # noqa: BLE001
            log.exception("dashboard: config reply not ingested")

    def stop(self) -> None:
        with self._lock:
            sub, session, self._sub, self.session = self._sub, self.session, None, None
        if sub is not None:
            with contextlib.suppress(Exception):
                sub.undeclare()
        if session is not None:
            session.close()


def make_app(state: FleetState, settings: GatewaySettings,
             stopping: asyncio.Event) -> web.Application:
    app = web.Application()

    async def index(_request: web.Request) -> web.Response:
        text = asset("index.html").decode("utf-8")
        text = text.replace("__VEHICLE__", json.dumps(settings.vehicle or ""))
        return web.Response(text=text, content_type="text/html",
                            headers={"Cache-Control": "no-store"})

    async def static(request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in _ASSETS or name == "index.html":
            raise web.HTTPNotFound()
        return web.Response(body=asset(name), content_type=_ASSETS[name],
                            headers={"Cache-Control": "no-store"})

    async def api_state(_request: web.Request) -> web.Response:
        return web.json_response(state.snapshot(), dumps=_dumps,
                                 headers={"Cache-Control": "no-store"})

    async def events(request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                           "Cache-Control": "no-store"})
        await resp.prepare(request)
        try:
            await resp.write(b"retry: 1000\n\n")
            while not stopping.is_set():
                await resp.write(f"data: {_dumps(state.snapshot())}\n\n".encode())
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(stopping.wait(), settings.push_period_s)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        return resp

    app.router.add_get("/", index)
    app.router.add_get("/assets/{name}", static)
    app.router.add_get("/api/state", api_state)
    app.router.add_get("/api/events", events)
    return app


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


async def serve(zenoh_config: Any, settings: GatewaySettings,
                dash: DashboardSettings | None = None,
                stop: asyncio.Event | None = None,
                ready: Any = None) -> None:
    """Run until ``stop`` is set. ``ready(url)`` is called once the port is bound."""
    stop = stop or asyncio.Event()
    state = FleetState(dash)
    feed = ZenohFeed(zenoh_config, state)
    feed.start()
    runner = None
    try:
        app = make_app(state, settings, stop)
        runner = web.AppRunner(app, handle_signals=False, shutdown_timeout=1.0)
        await runner.setup()
        site = web.TCPSite(runner, settings.host, settings.port)
        await site.start()
        sockets = site._server.sockets if site._server else []  # noqa: SLF001
        port = sockets[0].getsockname()[1] if sockets else settings.port
        host = f"[{settings.host}]" if ":" in settings.host else settings.host
        url = f"http://{host}:{port}/"
        if ready is not None:
            ready(url)
        while not stop.is_set():
            feed.query_configs(settings)
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), 1.0)
    finally:
        if runner is not None:
            await runner.cleanup()
        feed.stop()


def main(args: Any) -> int:
    """The CLI entry: ``shadowwing dashboard``."""
    import signal
    import sys

    from wire.zenoh_config import make_config

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        host, port = parse_listen(args.listen)
        settings = GatewaySettings(host=host, port=port, vehicle=args.vehicle)
        dash = DashboardSettings(stale_after_s=args.stale_after)
        connect = args.connect if args.connect else (None if args.zenoh_config
                                                     else DEFAULT_CONNECT)
        if args.zenoh_config and not Path(args.zenoh_config).is_file():
            raise ValueError(f"--zenoh-config {args.zenoh_config}: no such file")
        zconf = make_config(args.zenoh_config, listen=[] if not args.zenoh_config else None,
                            connect=connect)
    except Exception as exc:  # noqa: BLE001 - zenoh raises its own error type
        print(f"shadowwing dashboard: {exc}", file=sys.stderr)
        return 2

    async def run() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)

        def ready(url: str) -> None:
            print(f"shadowwing dashboard: {url}", flush=True)

        await serve(zconf, settings, dash, stop, ready)

    try:
        asyncio.run(run())
    except OSError as exc:
        print(f"shadowwing dashboard: cannot listen on {args.listen}: {exc}", file=sys.stderr)
        return 2
    return 0
