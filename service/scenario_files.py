"""Scenario files: the edge where TOML text (a built-in name or a path) becomes a
typed ``Scenario``; every failure is one ``ScenarioError`` naming the file and key."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from planner.scenarios import Scenario, scenario_from_mapping
from planner.settings import SettingsError

_PACKAGE = "service.scenarios"
_SUFFIX = ".toml"


class ScenarioError(SettingsError):
    """A scenario cannot be found, parsed or validated; the message names file and key."""


def builtin_names() -> list[str]:
    """Names of the built-in scenarios, sorted (file stems of service/scenarios/*.toml)."""
    root = resources.files(_PACKAGE)
    return sorted(entry.name[: -len(_SUFFIX)] for entry in root.iterdir()
                  if entry.name.endswith(_SUFFIX) and entry.is_file())


def _looks_like_path(text: str) -> bool:
    return text.endswith(_SUFFIX) or "/" in text or "\\" in text or Path(text).is_file()


def load_scenario_text(text: str, source: str, default_name: str = "custom") -> Scenario:
    """Parse TOML ``text``; ``source`` (a file name) prefixes every error message."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(_one_line(f"{source}: not valid TOML: {exc}")) from exc
    return scenario_from_document(data, source, default_name)


def scenario_from_document(data: object, source: str, default_name: str = "custom") -> Scenario:
    """Validate a parsed document; every failure is a one-line ``ScenarioError``."""
    try:
        return scenario_from_mapping(data, default_name=default_name)  # type: ignore[arg-type]
    except SettingsError as exc:
        raise ScenarioError(_one_line(f"{source}: {exc}")) from exc
    except (TypeError, ValueError, OverflowError) as exc:
        raise ScenarioError(_one_line(f"{source}: bad value: {exc}")) from exc


def _one_line(message: str) -> str:
    return " ".join(message.split())


def load_scenario(name_or_path: str) -> Scenario:
    """Load a built-in scenario by name, or a scenario TOML file by path."""
    if _looks_like_path(name_or_path):
        path = Path(name_or_path)
        if not path.is_file():
            raise ScenarioError(f"{path}: no such scenario file "
                                f"(built-in scenarios: {', '.join(builtin_names())})")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{path}: cannot read: {exc}") from exc
        return load_scenario_text(text, str(path), default_name=path.stem)
    names = builtin_names()
    if name_or_path not in names:
        raise ScenarioError(f"unknown scenario {name_or_path!r}; built-in scenarios: "
                            f"{', '.join(names)} (or give a path to a .toml file)")
    entry = resources.files(_PACKAGE).joinpath(name_or_path + _SUFFIX)
    return load_scenario_text(entry.read_text(encoding="utf-8"),
                              f"built-in scenario {name_or_path} ({name_or_path}{_SUFFIX})",
                              default_name=name_or_path)
