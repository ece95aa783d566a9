"""Security: MAVLink 2 signing on the daemon's link and Zenoh mutual TLS + access
control (examples/zenoh-tls-*.json5), on loopback with certificates generated here.

- The signing key file must be private (0600) and well formed; the key is never logged.
- With signing required, unsigned and wrongly signed frames are refused: commands to
  the (simulated) autopilot and telemetry to the daemon alike.
- Through the mTLS router, only the identities the access control allows reach the
  daemon: the target's track source, the operator's engage; an intruder with a
  certificate of the same CA but another name is filtered, one of another CA or
  without TLS cannot connect at all.
"""

from __future__ import annotations

import datetime
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from support.loopback import wait_until  # noqa: E402

from service.daemon.mavlink import MavlinkIO  # noqa: E402
from sim_bridge.runner import SimOptions, run_sim  # noqa: E402
from wire.telemetry import cmd_key, encode_command  # noqa: E402
from wire.tracks import encode_track, track_key  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
mav = mavutil.mavlink
KEY = bytes(range(100, 132))


def _port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- MAVLink signing --------------------------------------------------------------------


def _check_config(tmp_path: Path, key_mode: int, content: bytes) -> subprocess.CompletedProcess:
    key = tmp_path / "signing.key"
    key.write_bytes(content)
    key.chmod(key_mode)
    cfg = tmp_path / "daemon.toml"
    cfg.write_text('[mavlink]\nsigning_key_file = "signing.key"\n')
    return subprocess.run([sys.executable, "-m", "service.cli", "check-config", str(cfg)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)


def test_signing_key_file_must_be_private_and_well_formed(tmp_path):
    ok = _check_config(tmp_path, 0o600, KEY.hex().encode())
    assert ok.returncode == 0 and "signed" in ok.stdout, ok
    loose = _check_config(tmp_path, 0o644, KEY.hex().encode())
    assert loose.returncode == 2, loose
    assert "mavlink.signing_key_file" in loose.stderr and "chmod 600" in loose.stderr
    assert "0644" in loose.stderr and KEY.hex() not in loose.stderr + loose.stdout
    bad = _check_config(tmp_path, 0o600, b"not a key\n")
    assert bad.returncode == 2 and "32 raw bytes or 64 hex digits" in bad.stderr, bad
    assert "not a key" not in bad.stderr  # the file's content is never echoed


def _signed_link(port: int, key: bytes | None, system: int = 255):
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=system,
                                      source_component=190)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


@pytest.mark.parametrize("who", ["unsigned", "wrong key", "right key"])
def test_signed_autopilot_refuses_unsigned_and_wrongly_signed_commands(tmp_path, who):
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    key_file.chmod(0o600)
    port = _port()
    sender_key = {"unsigned": None, "wrong key": bytes(32), "right key": KEY}[who]
    gcs = _signed_link(port, sender_key)
    try:
        with run_sim(SimOptions(mavlink=[f"udpout:127.0.0.1:{port}"], airborne=True,
                                target=False, start_mode="FBWA",
                                signing_key_file=str(key_file))) as sim:
            assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None or \
                who != "right key"
            # the sim's frames reach us whatever our key: let the link learn the address
            wait_until(lambda: gcs.recv_msg() is not None or gcs.address is not None, 3.0, 0.05)
            for _ in range(10):  # DO_SET_MODE GUIDED (custom mode 15)
                gcs.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0,
                                          0, 0)
                time.sleep(0.1)
            changed = wait_until(lambda: sim.mode_name == "GUIDED", 2.0, 0.05)
            if who == "right key":
                assert changed, sim.mode_name
            else:
                assert not changed and sim.mode_name == "FBWA", sim.mode_name
    finally:
        gcs.close()


def test_daemon_refuses_unsigned_telemetry_when_signing_is_required():
    port = _port()
    io = MavlinkIO(f"udpin:127.0.0.1:{port}", signing_key=KEY, link_timeout_s=2.0)
    io.start()
    spoof = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                       source_component=1)
    try:
        for _ in range(15):  # an autopilot's heartbeat, unsigned
            spoof.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                     0, 0, 0)
            spoof.mav.global_position_int_send(0, -353632610, 1491652300, 684000, 100000,
                                               0, 0, 0, 0)
            time.sleep(0.1)
        assert not io.link_ok and io.state() is None and io.flavor is None
        assert io.stats()["bad_data"] >= 15, io.stats()
        assert io.stats()["received"] == 0
        # the same frames signed with the key are taken
        spoof.setup_signing(KEY, sign_outgoing=True)
        for _ in range(5):
            spoof.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                     0, 0, 0)
            time.sleep(0.1)
        assert wait_until(lambda: io.link_ok, 3.0, 0.05) and io.flavor == "ardupilot"
    finally:
        spoof.close()
        io.stop()


def test_the_signing_key_is_never_logged_or_recorded(tmp_path):
    key = tmp_path / "signing.key"
    key.write_text(KEY.hex() + "\n")
    key.chmod(0o600)
    cfg = tmp_path / "daemon.toml"
    cfg.write_text(f'[mavlink]\nurl = "udpin:127.0.0.1:{_port()}"\n'
                   f'signing_key_file = "signing.key"\n[zenoh]\n'
                   f'listen = ["tcp/127.0.0.1:{_port(socket.SOCK_STREAM)}"]\n'
                   '[log]\nlevel = "debug"\n')
    proc = subprocess.Popen([sys.executable, "-m", "service.cli", "run", "--config", str(cfg),
                             "--record", str(tmp_path / "rec")], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, cwd=ROOT)
    lines: list[bytes] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, b"")),
                              daemon=True)
    reader.start()
    try:  # a loaded machine starts the daemon in 3-6 s: wait for it, then 2 s of running
        end = time.monotonic() + 30.0
        while time.monotonic() < end and not any(b"shadowwing running" in ln for ln in lines):
            time.sleep(0.1)
        time.sleep(2.0)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        reader.join(timeout=5)
    text = b"".join(lines).decode(errors="replace")
    assert "shadowwing running" in text, text[-2000:]
    written = text + (tmp_path / "rec" / "record.jsonl").read_text()
    written += (tmp_path / "rec" / "daemon_summary.json").read_text()
    for form in (KEY.hex(), KEY.hex().upper(), repr(KEY), KEY.decode("latin-1")):
        assert form not in written
    assert "signing.key" in written  # the path is in the recorded config, not the key


# -- Zenoh mutual TLS + access control --------------------------------------------------


def _certs(folder: Path) -> dict[str, tuple[Path, Path]]:
    """A CA, the router (SAN 127.0.0.1), three identities, an intruder of the same CA
    and a rogue of another CA: {name: (cert.pem, key.pem)}; keys 0600."""
    from cryptography import x509  # in the test extra: a missing package is a failure
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.UTC)

    def name(cn: str):
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def write(tag: str, cert, key) -> tuple[Path, Path]:
        cp, kp = folder / f"{tag}.pem", folder / f"{tag}.key"
        cp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        kp.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                         serialization.PrivateFormat.PKCS8,
                                         serialization.NoEncryption()))
        kp.chmod(0o600)
        return cp, kp

    def ca(cn: str):
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(name(cn)).issuer_name(name(cn))
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=1))
                .add_extension(x509.BasicConstraints(ca=True, path_length=None), True)
                .sign(key, hashes.SHA256()))
        return cert, key

    def leaf(cn: str, issuer, issuer_key, server: bool = False):
        key = ec.generate_private_key(ec.SECP256R1())
        b = (x509.CertificateBuilder().subject_name(name(cn)).issuer_name(issuer.subject)
             .public_key(key.public_key()).serial_number(x509.random_serial_number())
             .not_valid_before(now - datetime.timedelta(minutes=5))
             .not_valid_after(now + datetime.timedelta(days=1))
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), True))
        import ipaddress

        sans = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
        b = b.add_extension(x509.SubjectAlternativeName(sans if server else
                                                        [x509.DNSName(cn)]), False)
        return b.sign(issuer_key, hashes.SHA256()), key

    ca_cert, ca_key = ca("shadowwing test CA")
    rogue_ca, rogue_key = ca("rogue CA")
    out = {"ca": write("ca", ca_cert, ca_key)}
    out["router"] = write("router", *leaf("router", ca_cert, ca_key, server=True))
    for cn in ("monitor-1", "target-1", "ground-1", "intruder"):
        out[cn] = write(cn, *leaf(cn, ca_cert, ca_key))
    out["rogue"] = write("rogue", *leaf("ground-1", rogue_ca, rogue_key))
    return out


def _tls_config(example: str, endpoint: str, ca: Path, cert: Path, key: Path, listen: bool):
    import zenoh

    conf = zenoh.Config.from_file(str(ROOT / "examples" / example))
    side = "listen" if listen else "connect"
    conf.insert_json5(f"{side}/endpoints", json.dumps([endpoint]))
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(ca)))
    conf.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(str(key)))
    conf.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(str(cert)))
    return conf


@pytest.fixture
def tls_router(tmp_path):
    import zenoh

    certs = _certs(tmp_path)
    port = _port(socket.SOCK_STREAM)
    endpoint = f"tls/127.0.0.1:{port}"
    router = zenoh.open(_tls_config("zenoh-tls-router.json5", endpoint, certs["ca"][0],
                                    *certs["router"], listen=True))
    sessions = []

    def client(who: str):
        cert, key = certs[who]
        s = zenoh.open(_tls_config("zenoh-tls-client.json5", endpoint, certs["ca"][0], cert,
                                   key, listen=False))
        sessions.append(s)
        return s

    try:
        yield {"client": client, "certs": certs, "endpoint": endpoint, "port": port,
               "ca": certs["ca"][0]}
    finally:
        for s in sessions:
            s.close()
        router.close()


def test_only_authorised_identities_reach_the_daemon(tls_router):
    from service.daemon.zenoh_io import ZenohIO

    conf = _tls_config("zenoh-tls-client.json5", tls_router["endpoint"], tls_router["ca"],
                       *tls_router["certs"]["monitor-1"], listen=False)
    daemon = ZenohIO(conf, "monitor-1", "target-1")
    daemon.start()
    try:
        time.sleep(0.5)
        target = tls_router["client"]("target-1")
        ground = tls_router["client"]("ground-1")
        intruder = tls_router["client"]("intruder")
        time.sleep(0.5)

        def track(lat: float) -> bytes:
            return encode_track("target-1", time.time(), lat, 149.16523, 684.0)

        # the intruder (a valid certificate of the flight's CA, another name) first
        for _ in range(10):
            intruder.put(track_key("target-1"), track(-35.30))
            intruder.put(cmd_key("monitor-1"), encode_command("engage", time.time(), "x"))
            ground.put(track_key("target-1"), track(-35.31))  # operator: no track rights
            time.sleep(0.05)
        time.sleep(1.0)
        assert daemon.tracks_received == 0 and daemon.drain_commands() == []
        assert daemon.counters()["commands_received"] == 0
        # the authorised identities get through
        for _ in range(5):
            target.put(track_key("target-1"), track(-35.363261))
            time.sleep(0.1)
        assert wait_until(lambda: daemon.latest_track() is not None, 3.0, 0.05)
        assert abs(daemon.latest_track()[0].lat_deg + 35.363261) < 1e-9
        ground.put(cmd_key("monitor-1"), encode_command("engage", time.time(), "ground-1"))
        assert wait_until(lambda: daemon.counters()["commands_received"] == 1, 3.0, 0.05)
        assert daemon.drain_commands() == ["engage"]
        assert daemon.tracks_received == 5  # not one of the intruder's
    finally:
        daemon.stop()


def test_other_ca_and_plain_tcp_cannot_connect(tls_router):
    import zenoh

    rogue_cert, rogue_key = tls_router["certs"]["rogue"]
    with pytest.raises(zenoh.ZError):
        tls_router["client"]("rogue")
    plain = zenoh.Config.from_json5(json.dumps({
        "mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{tls_router['port']}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain).close()
    assert rogue_cert.exists() and rogue_key.stat().st_mode & 0o077 == 0
