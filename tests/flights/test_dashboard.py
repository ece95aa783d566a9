"""The dashboard: FleetState on crafted samples, and the gateway (``shadowwing dashboard``
in its own process) against a live publisher on loopback, looked at in headless
Chromium through the DevTools protocol (Debian package ``chromium``)."""

from __future__ import annotations

import asyncio
import base64
import io
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from service.dashboard.gateway import parse_listen
from service.dashboard.state import DashboardSettings, FleetState
from wire.geodesy import Home, to_geodetic
from wire.telemetry import config_key, encode_plan, encode_status, plan_key, status_key
from wire.tracks import encode_track, track_key

HOME = Home(-35.363261, 149.165230, 584.0)
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# CI (.ci/run) installs Chromium and sets this: there a missing browser fails the page
# tests instead of skipping them
REQUIRE_BROWSER = "SHADOWWING_REQUIRE_BROWSER"
ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Clock:
    def __init__(self, t: float = 1.8e9) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def status_doc(vid: str = "monitor-1", tid: str = "target-1", **over) -> dict:
    doc = {"stamp_s": 1.8e9, "vehicle_id": vid, "state": "engaged", "target_id": tid,
           "track_age_s": 0.2, "dist3d_m": 150.0, "plan_latency_ms": 80.0,
           "solve_status": "converged", "deadline_misses": 0, "battery_J": 5.0e5,
           "setpoints_sent": 10, "link_ok": True, "mode": "GUIDED",
           "limits": {"airspeed_min_m_s": 10.0, "airspeed_max_m_s": 30.0,
                      "bank_max_deg": 45.0, "pitch_max_deg": 20.0, "pitch_min_deg": -20.0,
                      "loiter_radius_m": 80.0, "sources": {}}}
    doc.update(over)
    return doc


def flight(t_s: float, vid: str = "monitor-1", tid: str = "target-1", offset_m: float = 0.0):
    """Status, plan and track payloads of a made-up flight at time t_s: the target flies
    east at 15 m/s, the monitor 120 m south of it and 40 m higher, planning 20 slots."""
    tx, ty, tz = 15.0 * t_s, offset_m, 100.0
    mx, my, mz = tx, ty - 120.0, tz + 40.0
    lat, lon, alt = to_geodetic(HOME, tx, ty, tz)
    k = np.arange(20)[:, None]
    plan = np.array([mx, my, mz]) + k * np.array([3.0, 0.0, 0.0])
    fc = np.array([tx, ty, tz]) + k * np.array([3.0, 0.0, 0.0])
    stamp = 1.8e9 + t_s
    status = encode_status(status_doc(vid, tid, stamp_s=stamp,
                                      dist3d_m=math.hypot(120.0, 40.0),
                                      battery_J=5.0e5 - 50.0 * t_s,
                                      plan_latency_ms=60.0 + 10 * math.sin(t_s)))
    plan_b = encode_plan(vid, stamp, stamp, 0.2, "converged", plan, HOME, forecast_enu=fc,
                         iterations=3)
    track = encode_track(tid, stamp, lat, lon, alt, vn_m_s=0.0, ve_m_s=15.0, vd_m_s=0.0)
    return status, plan_b, track


CONFIG = {"ids": {"vehicle_id": "monitor-1", "target_id": "target-1"},
          "planner": {"slot_s": 0.2, "d_min_m": 100.0, "d_max_m": 200.0},
          "home": {"source": "config", "lat_deg": HOME.lat_deg, "lon_deg": HOME.lon_deg,
                   "alt_m": HOME.alt_m}}


# -- FleetState: pure -------------------------------------------------------------------

def test_state_decodes_the_documented_messages():
    clock = Clock()
    st = FleetState(clock=clock)
    assert st.ingest_config("monitor-1", json.dumps(CONFIG).encode())
    status, plan, track = flight(2.0)
    assert st.ingest(status_key("monitor-1"), status)
    assert st.ingest(plan_key("monitor-1"), plan)
    assert st.ingest(track_key("target-1"), track)
    snap = st.snapshot()
    v = snap["vehicles"]["monitor-1"]
    assert v["live"] == "live" and v["status"]["state"] == "engaged"
    assert v["config"]["d_min_m"] == 100.0 and v["config"]["d_max_m"] == 200.0
    # the home came from the config: the plan's first point is back at its ENU position
    assert snap["home"]["source"] == "config of monitor-1"
    assert v["plan"]["points"][0] == pytest.approx([30.0, -120.0, 140.0], abs=0.01)
    assert v["plan"]["forecast"][1] == pytest.approx([33.0, 0.0, 100.0], abs=0.01)
    # planned speed = |p1 - p0| / slot = 3 m / 0.2 s
    assert v["monitor"][-1][4] == pytest.approx(15.0, abs=0.01)
    t = snap["targets"]["target-1"]
    assert t["last"]["x_m"] == pytest.approx(30.0, abs=0.01) and t["last"]["speed_m_s"] == 15.0
    assert snap["rejects_total"] == 0 and snap["accepted"] == 3
    json.dumps(snap, allow_nan=False)  # the page's document is strict JSON


def test_state_goes_stale_and_hides_numbers():
    clock = Clock()
    st = FleetState(DashboardSettings(stale_after_s=2.0), clock=clock)
    assert st.snapshot()["vehicles"] == {}
    st.ingest(status_key("monitor-1"), flight(0.0)[0])
    clock.t += 1.9
    assert st.snapshot()["vehicles"]["monitor-1"]["live"] == "live"
    clock.t += 0.2
    v = st.snapshot()["vehicles"]["monitor-1"]
    assert v["live"] == "stale" and v["status"] is None and v["status_age_s"] == pytest.approx(2.1)
    assert v["history"], "the time plot keeps the past, marked by time"
    clock.t += 500.0  # past history_s: the plots empty too
    assert st.snapshot()["vehicles"]["monitor-1"]["history"] == []


MALFORMED = [
    (status_key("monitor-1"), b"\xff\xfe not utf-8", "status"),
    (status_key("monitor-1"), b"{not json", "status"),
    (status_key("monitor-1"), b'{"stamp_s": NaN}', "status"),
    (status_key("monitor-1"), json.dumps(status_doc(dist3d_m=-1)).encode(), "status"),
    (status_key("monitor-1"), json.dumps(status_doc(vehicle_id="other")).encode(), "status"),
    (status_key("monitor-1"), json.dumps({**status_doc(), "bogus": 1}).encode(), "status"),
    (status_key("monitor-1"), b"[1, 2, 3]", "status"),
    (status_key("monitor-1"), b"9" * 20000, "status"),
    (plan_key("monitor-1"), b'{"points": []}', "plan"),
    (plan_key("monitor-1"), json.dumps({"stamp_s": 1, "vehicle_id": "monitor-1",
                                        "plan_t0_s": 1, "slot_s": 0.2, "status": "converged",
                                        "points": [{"lat_deg": 95, "lon_deg": 0,
                                                    "alt_m": 0}]}).encode(), "plan"),
    (track_key("target-1"), b'{"target_id": "target-1", "stamp_s": 1e400}', "track"),
    (track_key("target-1"), encode_track("target-2", 1.8e9, -35.0, 149.0, 600.0), "track"),
]


def test_state_counts_malformed_and_keeps_the_good_state():
    clock = Clock()
    st = FleetState(clock=clock)
    status, plan, track = flight(1.0)
    st.ingest(status_key("monitor-1"), status)
    st.ingest(plan_key("monitor-1"), plan)
    st.ingest(track_key("target-1"), track)
    before = st.snapshot()
    for key, payload, kind in MALFORMED:
        n = st.snapshot()["rejects"][kind]
        assert st.ingest(key, payload) is False
        snap = st.snapshot()
        assert snap["rejects"][kind] == n + 1, (key, payload[:40])
        assert snap["last_reject"]["kind"] == kind and snap["last_reject"]["error"]
    assert not st.ingest_config("monitor-1", b"{bad")
    assert not st.ingest_config("monitor-1", json.dumps(
        {"planner": {"d_min_m": 300.0, "d_max_m": 100.0}}).encode())
    assert not st.ingest_config("monitor-1", None, "no config provider")
    after = st.snapshot()
    assert after["rejects_total"] == len(MALFORMED) + 3
    assert after["vehicles"]["monitor-1"]["status"] == before["vehicles"]["monitor-1"]["status"]
    assert after["vehicles"]["monitor-1"]["plan"] == before["vehicles"]["monitor-1"]["plan"]
    assert after["targets"]["target-1"]["last"] == before["targets"]["target-1"]["last"]
    assert st.ingest("shadowwing/monitor-1/cmd", b'{"command": "engage"}') is False
    assert st.snapshot()["ignored"] == 1 and st.snapshot()["rejects_total"] == after[
        "rejects_total"]


def test_state_several_vehicles_and_targets():
    clock = Clock()
    st = FleetState(clock=clock)
    for vid, tid, off in (("monitor-1", "target-1", 0.0), ("monitor-2", "target-2", 500.0)):
        for part, key in zip(flight(3.0, vid, tid, off),
                             (status_key(vid), plan_key(vid), track_key(tid)), strict=True):
            assert st.ingest(key, part)
    snap = st.snapshot()
    assert sorted(snap["vehicles"]) == ["monitor-1", "monitor-2"]
    assert sorted(snap["targets"]) == ["target-1", "target-2"]
    assert snap["vehicles"]["monitor-2"]["target_id"] == "target-2"
    dy = snap["targets"]["target-2"]["last"]["y_m"] - snap["targets"]["target-1"]["last"]["y_m"]
    assert dy == pytest.approx(500.0, abs=0.05)


def test_settings_and_listen_parsing_refuse_bad_values():
    with pytest.raises(ValueError, match="stale_after_s"):
        DashboardSettings(stale_after_s=math.nan)
    assert parse_listen("127.0.0.1:0") == ("127.0.0.1", 0)
    assert parse_listen("[::1]:8080") == ("::1", 8080)
    for bad in ("8080", "127.0.0.1:x", "127.0.0.1:70000", ":80"):
        with pytest.raises(ValueError, match="--listen"):
            parse_listen(bad)


# -- the gateway against a live publisher ---------------------------------------------------

class Publisher:
    """A made-up flight on Zenoh: status at 5 Hz, a plan and a track every 0.2 s, and the
    config queryable, from a peer listening on a free loopback port."""

    def __init__(self, port: int) -> None:
        import zenoh

        from wire.zenoh_config import make_config

        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.session = zenoh.open(make_config(listen=[self.endpoint]))
        self.queries = 0
        self._q = self.session.declare_queryable(config_key("monitor-1"), self._on_query)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.t0 = time.monotonic()
        self.sent = 0

    def _on_query(self, query) -> None:
        self.queries += 1
        query.reply(config_key("monitor-1"), json.dumps(CONFIG).encode())

    def start(self) -> Publisher:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            status, plan, track = flight(time.monotonic() - self.t0)
            self.session.put(status_key("monitor-1"), status)
            self.session.put(plan_key("monitor-1"), plan)
            self.session.put(track_key("target-1"), track)
            self.sent += 1
            self._stop.wait(0.2)

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    def stop_publishing(self) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def close(self) -> None:
        self.stop_publishing()
        try:
            self._q.undeclare()
        finally:
            self.session.close()


class Gateway:
    """``python -m service.cli dashboard`` in its own process, on a free port."""

    def __init__(self, connect: str, tmp: Path, stale_after_s: float = 1.5) -> None:
        self.port = free_port()
        self.log = open(tmp / "dashboard.log", "w+")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "dashboard", "--connect", connect,
             "--listen", f"127.0.0.1:{self.port}", "--stale-after", str(stale_after_s)],
            stdout=self.log, stderr=subprocess.STDOUT, cwd=ROOT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.url = f"http://127.0.0.1:{self.port}/"
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"dashboard exited: {self.output()}")
            try:
                self.state()
                return
            except OSError:
                time.sleep(0.1)
        raise RuntimeError(f"dashboard did not answer: {self.output()}")

    def state(self) -> dict:
        with urllib.request.urlopen(self.url + "api/state", timeout=2.0) as r:
            return json.loads(r.read())

    def output(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self.log.close()
        return self.proc.returncode


def wait_for(predicate, timeout_s: float, what: str):
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        last = predicate()
        if last:
            return last
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


class Chromium:
    """Headless Debian Chromium driven over the DevTools protocol (aiohttp websocket)."""

    def __init__(self, tmp: Path) -> None:
        if CHROMIUM is None:
            raise RuntimeError("chromium is not installed (Debian package chromium; "
                               ".ci/run installs it)")
        self.profile = Path(tempfile.mkdtemp(prefix="chromium-", dir=tmp))
        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", "--disable-extensions", "--hide-scrollbars",
             "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
             f"--user-data-dir={self.profile}", "--window-size=1300,1500", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = self.profile / "DevToolsActivePort"
        wait_for(lambda: port_file.exists() and port_file.read_text().count("\n") >= 1, 20.0,
                 "chromium's DevToolsActivePort")
        self.port = int(port_file.read_text().split()[0])
        self.loop = asyncio.new_event_loop()
        self.loop.run_until_complete(self._connect())

    async def _connect(self) -> None:
        import aiohttp

        self.http = aiohttp.ClientSession()
        async with self.http.get(f"http://127.0.0.1:{self.port}/json/list") as r:
            pages = [p for p in await r.json() if p["type"] == "page"]
        self.ws = await self.http.ws_connect(pages[0]["webSocketDebuggerUrl"], max_msg_size=0)
        self.next_id = 0

    async def _call(self, method: str, **params):
        self.next_id += 1
        my = self.next_id
        await self.ws.send_json({"id": my, "method": method, "params": params})
        while True:
            msg = await asyncio.wait_for(self.ws.receive_json(), 20.0)
            if msg.get("id") == my:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def call(self, method: str, **params):
        return self.loop.run_until_complete(self._call(method, **params))

    def eval(self, expression: str):
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return res["result"].get("value")

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        try:
            async def shut():
                await self.ws.close()
                await self.http.close()
            self.loop.run_until_complete(shut())
            self.loop.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
            shutil.rmtree(self.profile, ignore_errors=True)


def changed_pixels(a: bytes, b: bytes) -> int:
    from PIL import Image

    ia = np.asarray(Image.open(io.BytesIO(a)).convert("RGB"), dtype=np.int16)
    ib = np.asarray(Image.open(io.BytesIO(b)).convert("RGB"), dtype=np.int16)
    assert ia.shape == ib.shape
    return int(np.count_nonzero(np.abs(ia - ib).sum(axis=2) > 30))


def require_chromium() -> None:
    """Skip a page test where no Chromium is on PATH; fail it where the environment
    says a browser is required."""
    if CHROMIUM is not None:
        return
    reason = "chromium is not on PATH (Debian package chromium; .ci/run installs it)"
    if os.environ.get(REQUIRE_BROWSER, "") not in ("", "0"):
        pytest.fail(f"{reason} and {REQUIRE_BROWSER} is set", pytrace=False)
    pytest.skip(reason)


@pytest.fixture
def live(tmp_path):
    require_chromium()
    pub = Publisher(free_port()).start()
    gw = browser = None
    try:
        gw = Gateway(pub.endpoint, tmp_path)
        browser = Chromium(tmp_path)
        yield pub, gw, browser
    finally:
        if browser is not None:
            browser.close()
        if gw is not None:
            gw.stop()
        pub.close()


def test_page_updates_live_and_goes_stale(live, tmp_path):
    pub, gw, browser = live
    state = wait_for(lambda: (s := gw.state())["vehicles"].get("monitor-1", {}).get("config")
                     and s["targets"].get("target-1", {}).get("last") and s, 10.0,
                     "status, plan, track and config through the gateway")
    v = state["vehicles"]["monitor-1"]
    assert v["live"] == "live" and v["status"]["state"] == "engaged"
    assert v["config"]["d_max_m"] == 200.0 and pub.queries >= 1
    browser.call("Page.enable")
    browser.call("Page.navigate", url=gw.url)
    card = 'document.querySelector(\'.vcard[data-vehicle="monitor-1"]\')'
    wait_for(lambda: browser.eval(f"{card} && {card}.querySelector('[data-field=live]')"
                                  ".textContent") == "live", 10.0, "the live badge")
    assert browser.eval(f"{card}.querySelector('[data-field=state]').textContent") == "engaged"
    assert browser.eval("document.getElementById('banner').dataset.live") == "live"
    shot_a = browser.screenshot()
    x_a = gw.state()["targets"]["target-1"]["last"]["x_m"]
    time.sleep(2.5)
    shot_b = browser.screenshot()
    x_b = gw.state()["targets"]["target-1"]["last"]["x_m"]
    assert x_b - x_a == pytest.approx(15.0 * 2.5, abs=10.0), "the target flies at 15 m/s"
    moved = changed_pixels(shot_a, shot_b)
    assert moved > 500, f"only {moved} pixels changed in 2.5 s of flight"
    (tmp_path / "live.png").write_bytes(shot_b)
    if os.environ.get("SHADOWWING_SCREENSHOT"):
        Path(os.environ["SHADOWWING_SCREENSHOT"]).write_bytes(shot_b)

    # malformed telemetry on the bus: counted, shown, and the page keeps updating
    for key, payload, _kind in MALFORMED:
        pub.put(key, payload)
    wait_for(lambda: gw.state()["rejects_total"] >= len(MALFORMED), 5.0, "rejects counted")
    wait_for(lambda: int(browser.eval("document.getElementById('rejects').dataset.rejects"))
             >= len(MALFORMED), 5.0, "rejects shown on the page")
    count = gw.state()["vehicles"]["monitor-1"]["status_count"]
    wait_for(lambda: gw.state()["vehicles"]["monitor-1"]["status_count"] >= count + 5, 5.0,
             "statuses still accepted after the garbage")
    assert browser.eval(f"{card}.querySelector('[data-field=live]').textContent") == "live"
    assert browser.eval("document.getElementById('banner').dataset.live") == "live"

    # the flight stops: the page says stale and shows no old numbers as current
    pub.stop_publishing()
    wait_for(lambda: gw.state()["vehicles"]["monitor-1"]["live"] == "stale", 5.0,
             "stale in /api/state")
    wait_for(lambda: browser.eval("document.getElementById('banner').dataset.live") == "stale",
             5.0, "the stale banner")
    assert browser.eval(f"{card}.querySelector('[data-field=live]').textContent") == "stale"
    assert browser.eval(f"{card}.querySelector('[data-field=state]')") is None
    assert gw.state()["vehicles"]["monitor-1"]["status"] is None
    assert "Traceback" not in gw.output()


def test_gateway_refuses_bad_arguments(tmp_path):
    for args, text in ((["--listen", "nope"], "--listen"),
                       (["--zenoh-config", str(tmp_path / "missing.json5")], "no such file")):
        r = subprocess.run([sys.executable, "-m", "service.cli", "dashboard", *args],
                           capture_output=True, text=True, timeout=30, cwd=ROOT)
        assert r.returncode == 2 and text in r.stderr, r.stderr


def test_demo_with_dashboard(tmp_path):
    """``shadowwing demo --dashboard``: the gateway's state follows the real daemon and
    simulator (22 s on 2 shared cores, 2026-12-15)."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", "demo", "--duration", "8",
                             "--out", str(tmp_path / "demo"), "--no-plots",
                             "--dashboard", f"127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=ROOT)
    try:
        first = proc.stdout.readline()
        assert f"dashboard at http://127.0.0.1:{port}/" in first, first

        def engaged():
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=2) as r:
                s = json.loads(r.read())
            v = s["vehicles"].get("monitor-1") or {}
            ok = (v.get("live") == "live" and (v.get("status") or {}).get("state") == "engaged"
                  and v.get("plan") and (v.get("config") or {}).get("d_max_m")
                  and (s["targets"].get("target-1") or {}).get("last"))
            return s if ok else None

        s = wait_for(engaged, 90.0, "an engaged, live vehicle on the demo's dashboard")
        assert s["rejects_total"] == 0, s["last_reject"]
        assert proc.wait(120) == 0, proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
