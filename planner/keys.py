"""The one loader of every TOML table (scenario files and the daemon's config).

Each key is declared once (default, doc, rules) and checked the same from code or file;
``reference`` renders the key tables of the docs (docs/scenarios.md, *Rules*)."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import numbers
import re
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

Check = Callable[[Any], str | None]  # returns what is wrong with a value, or None

# unit symbols written upper case in file keys (SI: J, W); every other token is as is
_UPPER_UNITS = {"j": "J", "w": "W"}


def file_key(name: str) -> str:
    """The key of attribute ``name`` in a file (SI symbol case: ``capacity_j`` ->
    ``capacity_J``, ``irradiance_w_m2`` -> ``irradiance_W_m2``)."""
    return "_".join(_UPPER_UNITS.get(token, token) for token in name.split("_"))


def one_line(text: str) -> str:
    """``text`` if printable, else as a JSON string (a key holding a newline)."""
    return text if text.isprintable() else json.dumps(text)


def key_name(name: Any) -> str:
    """A TOML key as a message shows it: bare if it is a bare key, else quoted."""
    name = str(name)
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)


def show(value: Any) -> str:
    """A value as a TOML reader would name it, short and on one line."""
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list | tuple):
        return "an array"
    if value is None:
        return "nothing (null)"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class SettingsError(ValueError):
    """A setting is unknown, of the wrong type or out of range.

    ``SettingsError(key, reason)``: ``str(err)`` is ``key: reason`` on one line, ``key``
    is ``section.key`` (or the section alone). ``SettingsError(message)``: a whole
    message, for problems that are not one key's.
    """

    def __init__(self, key: str, reason: str | None = None) -> None:
        if reason is None:
            self.key, self.reason = "", str(key)
        else:
            self.key, self.reason = one_line(str(key)), " ".join(str(reason).split())
        super().__init__(*((key,) if reason is None else (key, reason)))

    def __str__(self) -> str:
        return f"{self.key}: {self.reason}" if self.key else self.reason


@dataclasses.dataclass(frozen=True)
class Key:
    """A key's doc and the rules ``check_fields`` applies after the type check."""

    doc: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] | None = None
    check: Check | None = None
    allowed_doc: str = ""  # the "allowed" column when a check says more than the range
    default_doc: str = ""  # the "default" column when the default is set elsewhere


def key(default: Any = dataclasses.MISSING, doc: str = "", *,
        factory: Callable[[], Any] | None = None, gt: float | None = None,
        ge: float | None = None, lt: float | None = None, le: float | None = None,
        choices: tuple[str, ...] | None = None, check: Check | None = None,
        allowed_doc: str = "", default_doc: str = "") -> Any:
    """A dataclass field declaring one TOML key: default, doc and rules."""
    meta = {"key": Key(doc, gt, ge, lt, le, choices, check, allowed_doc, default_doc)}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def rules_of(f: dataclasses.Field) -> Key:
    rules = f.metadata.get("key")
    if rules is None:
        raise TypeError(f"field {f.name} is not declared with planner.keys.key")
    return rules


_HINTS: dict[type, dict[str, Any]] = {}


def hints(cls: type) -> dict[str, Any]:
    """The resolved annotations of dataclass ``cls`` (cached)."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


# ---------------------------------------------------------------------------------------
# type check
# ---------------------------------------------------------------------------------------


class _Bad(Exception):
    """What is wrong with a value (the key is added by the caller)."""


def _optional(hint: Any) -> tuple[bool, Any]:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return True, args[0]
        raise TypeError(f"unsupported annotation {hint!r}")  # a programming error
    return False, hint


def _item(hint: Any) -> Any | None:
    """X of ``tuple[X, ...]``, or None for any other annotation."""
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return args[0]
        raise TypeError(f"unsupported annotation {hint!r}")
    return None


def _noun(hint: Any) -> str:
    """What a value of ``hint`` is, for a message: "a number", "an array of strings"."""
    item = _item(hint)
    if item is not None:
        inner = _noun(item)
        if inner.startswith("an array of "):
            return "an array of arrays of " + inner.removeprefix("an array of ")
        return "an array of " + {"a number": "numbers", "a string": "strings",
                                 "an integer": "integers"}.get(inner, "values")
    return {bool: "true or false", int: "an integer", float: "a number",
            str: "a string"}.get(hint, "a value")


def _convert(value: Any, hint: Any) -> Any:
    """``value`` checked against ``hint`` and converted (int -> float, array -> tuple,
    string -> enum member); raises _Bad with what is wrong."""
    optional, hint = _optional(hint)
    if value is None and optional:
        return None
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise _Bad(f"must be true or false, got {show(value)}")
    if hint is int:
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            return int(value)
        raise _Bad(f"must be an integer, got {show(value)}")
    if hint is float:
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            raise _Bad(f"must be a number, got {show(value)}")
        try:
            number = float(value)
        except OverflowError:
            raise _Bad("is too large for a float") from None
        if not math.isfinite(number):
            raise _Bad(f"must be a finite number, got {show(value)}")
        return number
    if hint is str:
        if isinstance(value, str):
            return value
        raise _Bad(f"must be a string, got {show(value)}")
    item = _item(hint)
    if item is not None:
        if not isinstance(value, list | tuple):
            raise _Bad(f"must be {_noun(hint)}, got {show(value)}")
        out = []
        for i, element in enumerate(value):
            try:
                out.append(_convert(element, item))
            except _Bad as exc:
                text = str(exc)
                raise _Bad(f"[{i}]{'' if text.startswith('[') else ' '}{text}") from None
        return tuple(out)
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        if isinstance(value, hint):
            return value
        for member in hint:
            if isinstance(value, str) and value == member.value:
                return member
        raise _Bad(f"must be one of {', '.join(str(m.value) for m in hint)}, "
                   f"got {show(value)}")
    raise TypeError(f"unsupported annotation {hint!r}")  # a programming error


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def range_text(rules: Key) -> str:
    """The numeric range of ``rules`` as text: "in 1..255", "> 0 and < 1", ""."""
    if rules.ge is not None and rules.le is not None:
        return f"in {_num(rules.ge)}..{_num(rules.le)}"
    lo = (f"> {_num(rules.gt)}" if rules.gt is not None
          else f">= {_num(rules.ge)}" if rules.ge is not None else "")
    hi = (f"< {_num(rules.lt)}" if rules.lt is not None
          else f"<= {_num(rules.le)}" if rules.le is not None else "")
    return " and ".join(t for t in (lo, hi) if t)


def _check_rules(value: Any, rules: Key) -> None:
    if value is None:
        return
    if isinstance(value, int | float) and not isinstance(value, bool):
        if ((rules.gt is not None and not value > rules.gt)
                or (rules.ge is not None and not value >= rules.ge)
                or (rules.lt is not None and not value < rules.lt)
                or (rules.le is not None and not value <= rules.le)):
            raise _Bad(f"must be {range_text(rules)}, got {show(value)}")
    if rules.choices is not None and value not in rules.choices:
        raise _Bad(f"must be one of {', '.join(rules.choices)}, got {show(value)}")
    if rules.check is not None:
        problem = rules.check(value)
        if problem:
            raise _Bad(problem)


_PLANS: dict[type, dict[str, tuple[str, Any, Key | None]]] = {}


def _plan(cls: type) -> dict[str, tuple[str, Any, Key | None]]:
    """field name -> (file key, annotation, rules or None), cached per class."""
    if cls not in _PLANS:
        _PLANS[cls] = {f.name: (file_key(f.name), hints(cls)[f.name], f.metadata.get("key"))
                       for f in dataclasses.fields(cls)}
    return _PLANS[cls]


def check_value(cls: type, name: str, value: Any, section: str) -> Any:
    """``value`` for field ``name`` of section ``cls``, checked and converted; raises
    SettingsError naming ``section.<file key>``."""
    fkey, hint, rules = _plan(cls)[name]
    if rules is None:
        raise TypeError(f"field {name} is not declared with planner.keys.key")
    try:
        value = _convert(value, hint)
        _check_rules(value, rules)
    except _Bad as exc:
        raise SettingsError(f"{section}.{fkey}", str(exc)) from None
    return value


def check_fields(obj: Any, section: str | None = None) -> None:
    """Check and convert every field of the section ``obj`` in place (its
    ``__post_init__`` calls this); ``section`` defaults to the class's SECTION."""
    cls = type(obj)
    section = section or cls.SECTION
    for name, (_, _, rules) in _plan(cls).items():
        if rules is None:  # not a TOML key (a subclass's extra field)
            continue
        value = check_value(cls, name, getattr(obj, name), section)
        object.__setattr__(obj, name, value)


T = TypeVar("T")


def build(cls: type[T], data: Any, section: str) -> T:
    """Section ``cls`` from a mapping (a TOML table; None = empty) whose keys are the
    fields' ``file_key`` names; every error is one SettingsError naming the key."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise SettingsError(section, f"must be a table [{section}], got {show(data)}")
    to_attr = {file_key(f.name): f.name for f in dataclasses.fields(cls)}  # type: ignore
    cased = {k.lower(): k for k in to_attr if k != k.lower()}
    for name in sorted(data, key=str):
        if name in to_attr:
            continue
        if isinstance(name, str) and name.lower() in cased:
            raise SettingsError(f"{section}.{key_name(name)}",
                                f"write {cased[name.lower()]} (unit symbols J and W are "
                                f"upper case)")
        raise SettingsError(f"{section}.{key_name(name)}",
                            f"unknown key; allowed in [{section}]: {', '.join(to_attr)}")
    kwargs = {to_attr[k]: check_value(cls, to_attr[k], v, section) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except SettingsError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:  # a cross-key rule's own error
        raise SettingsError(section, str(exc)) from None


def check_sections(data: Mapping, allowed: typing.Iterable[str]) -> None:
    """Refuse a document with a section not in ``allowed`` (naming the first)."""
    allowed = tuple(allowed)
    unknown = sorted((s for s in data if s not in allowed), key=str)
    if unknown:
        raise SettingsError(key_name(unknown[0]),
                            f"unknown section; allowed: {', '.join(allowed)}")


# ---------------------------------------------------------------------------------------
# key reference
# ---------------------------------------------------------------------------------------


def _type_text(hint: Any) -> str:
    optional, inner = _optional(hint)
    if isinstance(inner, type) and issubclass(inner, enum.Enum):
        text = "string"
    elif _item(inner) is not None:
        text = _noun(inner).removeprefix("an ")
    else:
        text = {bool: "bool", int: "integer", float: "number", str: "string"}[inner]
    return f"{text}, optional" if optional else text


def _default_text(value: Any) -> str:
    if isinstance(value, enum.Enum):
        value = value.value
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_default_text(v) for v in value) + "]"
    return _num(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def documented(cls: type) -> dict[str, str]:
    """file key -> doc of every key of section ``cls``; RuntimeError if one has none."""
    docs = {file_key(f.name): rules_of(f).doc for f in dataclasses.fields(cls)}
    missing = [k for k, d in docs.items() if not d]
    if missing:
        raise RuntimeError(f"undocumented key(s) of {cls.__name__}: {', '.join(missing)}")
    return docs


def reference(cls: type, section: str) -> str:
    """Section ``cls``'s keys as a Markdown table under a ``### [section]`` heading."""
    documented(cls)
    defaults = cls()
    lines = [f"### [{section}]", "", "| key | type | default | allowed | meaning |",
             "| --- | --- | --- | --- | --- |"]
    for f in dataclasses.fields(cls):
        r = rules_of(f)
        _, inner = _optional(hints(cls)[f.name])
        choices = r.choices or (tuple(str(m.value) for m in inner)
                                if isinstance(inner, type) and issubclass(inner, enum.Enum)
                                else None)
        allowed = (r.allowed_doc or (" | ".join(choices) if choices else "")
                   or range_text(r) or "any")
        default = r.default_doc or f"`{_default_text(getattr(defaults, f.name))}`"
        lines.append(f"| `{file_key(f.name)}` | {_type_text(hints(cls)[f.name])} | "
                     f"{_cell(default)} | {_cell(allowed)} | {_cell(r.doc)} |")
    return "\n".join(lines) + "\n"
