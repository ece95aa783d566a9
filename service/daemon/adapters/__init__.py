"""From plan to autopilot: one adapter per autopilot flavour and command strategy.

``make_adapter(flavor, strategy, **tuning)`` builds one (docs/daemon.md, *What each
autopilot is sent*)."""

from __future__ import annotations

from service.daemon.adapters.ardupilot import (
    ArduPilotAttitude,
    ArduPilotCarrot,
    ArduPilotFarCarrot,
    ArduPilotHeading,
)
from service.daemon.adapters.base import Adapter, AdapterError
from service.daemon.adapters.px4 import Px4Attitude, Px4Position

_CLASSES: dict[str, dict[str, type[Adapter]]] = {
    "ardupilot": {"attitude": ArduPilotAttitude, "heading": ArduPilotHeading,
                  "far-carrot": ArduPilotFarCarrot, "carrot": ArduPilotCarrot},
    "px4": {"position": Px4Position, "attitude": Px4Attitude},
}
STRATEGIES: dict[str, tuple[str, ...]] = {f: tuple(s) for f, s in _CLASSES.items()}
# Chosen from the closed-loop numbers (docs/bench.md, *The daemon's edges measured alone*):
# only these laws hold a weave, and on PX4 only attitude closes the along-track gap.
DEFAULT_STRATEGY: dict[str, str] = {"ardupilot": "attitude", "px4": "position"}


def make_adapter(flavor: str, strategy: str | None = None, **tuning) -> Adapter:
    """The adapter for ``flavor`` (ardupilot | px4) and ``strategy`` (None: the
    flavour's default); ``tuning`` overrides the strategy's tuning fields. Unknown names
    raise AdapterError (a ValueError) naming the allowed ones."""
    if flavor not in _CLASSES:
        raise AdapterError(f"unknown autopilot flavor {flavor!r}; allowed: "
                           f"{', '.join(_CLASSES)}")
    strategy = DEFAULT_STRATEGY[flavor] if strategy is None else strategy
    if strategy not in _CLASSES[flavor]:
        raise AdapterError(f"unknown {flavor} strategy {strategy!r}; allowed: "
                           f"{', '.join(STRATEGIES[flavor])}")
    return _CLASSES[flavor][strategy](**tuning)


__all__ = ["Adapter", "AdapterError", "DEFAULT_STRATEGY", "STRATEGIES", "make_adapter"]
