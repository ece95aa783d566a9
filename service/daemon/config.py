"""The daemon's TOML config: loading, file paths and the signing key file, output.

Keys are declared once with ``planner.keys.key``; every failure is one ``ConfigError``
line naming the file and key (docs/deploy.md)."""

from __future__ import annotations

import dataclasses
import enum
import os
import stat
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from planner.keys import SettingsError, build, check_sections, documented, reference, show
from planner.settings import (
    BatterySettings,
    FixedWingSettings,
    PlannerSettings,
    SolarSettings,
    VehicleModel,
    file_key,
)
from service.daemon.config_sections import (  # re-exported: callers import them from here
    AdapterConfig,
    ConfigError,
    EngagementConfig,
    HomeConfig,
    IdsConfig,
    LogConfig,
    MavlinkConfig,
    PlannerFaultsConfig,
    PredictorConfig,
    RecordConfig,
    TrackConfig,
    ZenohSection,
)

__all__ = [
    "SECTIONS", "AdapterConfig", "ConfigError", "DaemonConfig", "EngagementConfig",
    "HomeConfig", "IdsConfig", "LogConfig", "MavlinkConfig", "PlannerFaultsConfig",
    "PredictorConfig", "RecordConfig", "TrackConfig", "ZenohSection", "check_config_main",
    "check_paths", "config_from_mapping", "config_to_dict", "documented_keys", "explain",
    "load_config", "signing_key_bytes", "summary",
]


@dataclass(frozen=True)
class DaemonConfig:
    """Everything ``shadowwing run`` is configured with (one attribute per section)."""

    ids: IdsConfig = field(default_factory=IdsConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    zenoh: ZenohSection = field(default_factory=ZenohSection)
    home: HomeConfig = field(default_factory=HomeConfig)
    tracks: TrackConfig = field(default_factory=TrackConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)
    engagement: EngagementConfig = field(default_factory=EngagementConfig)
    adapter: AdapterConfig = field(default_factory=AdapterConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    log: LogConfig = field(default_factory=LogConfig)
    planner_faults: PlannerFaultsConfig = field(default_factory=PlannerFaultsConfig)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    vehicle: VehicleModel = field(default_factory=VehicleModel)


_CLASSES: dict[str, type] = {
    "ids": IdsConfig, "mavlink": MavlinkConfig, "zenoh": ZenohSection, "home": HomeConfig,
    "tracks": TrackConfig, "predictor": PredictorConfig, "engagement": EngagementConfig,
    "adapter": AdapterConfig, "record": RecordConfig, "log": LogConfig,
    "planner_faults": PlannerFaultsConfig, "planner": PlannerSettings,
    "fixed_wing": FixedWingSettings, "solar": SolarSettings, "battery": BatterySettings}
SECTIONS: tuple[str, ...] = tuple(_CLASSES)
"""Every TOML section, in the order the docs list them."""
_VEHICLE_ATTR = {"fixed_wing": "airframe", "solar": "solar", "battery": "battery"}


# ---------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------


def config_from_mapping(data: dict, source: str = "<config>") -> DaemonConfig:
    """Build a DaemonConfig from a parsed TOML document (or ``config_to_dict``'s output)."""
    try:
        if not isinstance(data, dict):
            raise ConfigError(source, "<document>",
                              f"must be a table of sections, got {show(data)}")
        check_sections(data, SECTIONS)
        built = {name: build(cls, data[name], name) for name, cls in _CLASSES.items()
                 if name in data}
        vehicle = VehicleModel(**{_VEHICLE_ATTR[name]: built.pop(name)
                                  for name in list(built) if name in _VEHICLE_ATTR})
        return DaemonConfig(vehicle=vehicle, **built)
    except ConfigError as exc:
        raise exc.with_source(source) from None
    except SettingsError as exc:
        raise ConfigError(source, exc.key or "<document>", exc.reason) from None


def _resolve(cfg: DaemonConfig, folder: Path) -> DaemonConfig:
    def rel(name: str) -> str:
        return str(folder / name) if name and not Path(name).is_absolute() else name

    zenoh = dataclasses.replace(cfg.zenoh, config_file=rel(cfg.zenoh.config_file))
    mav = dataclasses.replace(cfg.mavlink, signing_key_file=rel(cfg.mavlink.signing_key_file))
    return dataclasses.replace(cfg, zenoh=zenoh, mavlink=mav)


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate a TOML config file; every failure is a one-line ConfigError."""
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(source, "<file>", f"cannot read: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "<file>", f"not UTF-8 text: {exc.reason} at byte "
                          f"{exc.start}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "<file>", f"not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses per nested array / inline table
        raise ConfigError(source, "<file>", "not usable TOML: arrays or tables nested too "
                          "deeply") from None
    return _resolve(config_from_mapping(data, source), path.parent)


def check_paths(cfg: DaemonConfig, source: str = "<config>") -> None:
    """Check that the files the config names exist and are readable (check-config does)."""
    for key, name in (("zenoh.config_file", cfg.zenoh.config_file),
                      ("mavlink.signing_key_file", cfg.mavlink.signing_key_file)):
        if not name:
            continue
        try:
            with open(name, "rb") as fh:
                data = fh.read(4096) if key == "mavlink.signing_key_file" else b""
                mode = os.fstat(fh.fileno()).st_mode
        except OSError as exc:
            raise ConfigError(source, key, f"cannot read {name}: {exc.strerror or exc}") \
                from None
        if key == "mavlink.signing_key_file":
            _check_signing_key(source, name, data, mode)


def signing_key_bytes(data: bytes) -> bytes | None:
    """The 32-byte MAVLink signing key in a key file's content: 32 raw bytes, or 64 hex
    digits (surrounding whitespace allowed); None for anything else."""
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64 and all(c in b"0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text.decode("ascii"))
    return None


def _check_signing_key(source: str, name: str, data: bytes, mode: int) -> None:
    """The MAVLink signing key file: private to its owner (no group/other permission
    bits, like ssh's private keys) and 32 raw bytes or 64 hex digits. The key itself
    never appears in a message."""
    key = "mavlink.signing_key_file"
    if mode & 0o077:
        raise ConfigError(source, key, f"{name} is accessible by group or others (mode "
                          f"{stat.S_IMODE(mode):04o}); the signing key must be private: "
                          f"chmod 600 {name}")
    if signing_key_bytes(data) is not None:
        return
    raise ConfigError(source, key, f"{name} does not hold a MAVLink signing key (32 raw "
                      f"bytes or 64 hex digits; it holds {len(data)} bytes)")


# ---------------------------------------------------------------------------------------
# output: dict, docs, check-config
# ---------------------------------------------------------------------------------------


def _section_value(cfg: DaemonConfig, section: str) -> Any:
    if section in _VEHICLE_ATTR:
        return getattr(cfg.vehicle, _VEHICLE_ATTR[section])
    return getattr(cfg, section)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, enum.Enum):
        return value.value
    return value


def config_to_dict(cfg: DaemonConfig) -> dict[str, dict[str, Any]]:
    """The config as plain JSON-able data, one table per TOML section (unset = None)."""
    out: dict[str, dict[str, Any]] = {}
    for section in SECTIONS:
        obj = _section_value(cfg, section)
        out[section] = {file_key(f.name): _plain(getattr(obj, f.name))
                        for f in dataclasses.fields(obj)}
    return out


def documented_keys() -> dict[str, dict[str, str]]:
    """section -> key -> doc for every key; raises RuntimeError for an undocumented key."""
    return {section: documented(cls) for section, cls in _CLASSES.items()}


def explain() -> str:
    """The key reference as Markdown, one table per section (docs/deploy.md embeds it)."""
    return "\n".join(reference(cls, section) for section, cls in _CLASSES.items())


def summary(cfg: DaemonConfig) -> str:
    """One line: who tails whom, over which links, with which planner."""
    m, z = cfg.mavlink, cfg.zenoh
    link = f"{m.url} @ {m.baud} baud" if m.url.startswith("/") else m.url
    zen = []
    if z.config_file:
        zen.append(f"file {z.config_file}")
    if z.connect:
        zen.append("connect " + ",".join(z.connect))
    if z.listen:
        zen.append("listen " + ",".join(z.listen))
    return (f"{cfg.ids.vehicle_id} tails {cfg.ids.target_id}; mavlink {link} (flavor "
            f"{m.flavor}{', signed' if m.signing_key_file else ''}); zenoh "
            f"{'; '.join(zen) or 'peer on tcp/127.0.0.1:7447'}; home {cfg.home.source}; "
            f"predictor {cfg.predictor.kind}; horizon {cfg.planner.horizon} x "
            f"{cfg.planner.slot_s:g} s; auto_engage {str(cfg.engagement.auto_engage).lower()}")


def check_config_main(path: str | Path) -> int:
    """``shadowwing check-config FILE``: 0 and "ok: ..." on stdout, or 2 and one line on
    stderr (unreadable file, invalid TOML, any bad key; never a traceback)."""
    try:
        cfg = load_config(path)
        check_paths(cfg, str(path))
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    print(f"ok: {path}: {summary(cfg)}")
    return 0
