"""The verdict rules of the Section V report: pure functions from measured numbers to
agree / partly / disagree / not tested, each stated in the report and tested both ways."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Claim:
    figure: str
    claim: str  # the paper's claim, in our words
    measured: str
    verdict: str  # "agree" | "disagree" | "partly" | "not tested"
    why: str
    setup: str = "as configured"  # which battery setup, seeds, rule


def verdict_of(ok: bool, partly: bool = False) -> str:
    return "agree" if ok else ("partly" if partly else "disagree")


def iterations_to_within(history: Sequence[float], final: float | None = None,
                         rel: float = 0.01) -> int | None:
    """First iteration (1-based) whose objective is within ``rel`` of ``final`` (default:
    the history's last value), scaled by max(|final|, 1 J)."""
    if not len(history):
        return None
    final = history[-1] if final is None else final
    scale = max(abs(final), 1.0)
    for i, h in enumerate(history, 1):
        if abs(h - final) <= rel * scale:
            return i
    return None


def convergence_verdict(iterations: Sequence[int], converged: Sequence[bool], cap: int,
                        within: int = 10) -> tuple[str, dict[str, float]]:
    """"Converges within ``within`` iterations": a slot that stops at the cap without
    meeting the tolerance counts as not converged. disagree when half or more of the
    slots hit the cap; agree when the median converged slot needs <= ``within``
    iterations and at most 10 % of the slots hit the cap; partly otherwise."""
    its = np.asarray(iterations, dtype=float)
    ok = np.asarray(converged, dtype=bool)
    if its.size == 0:
        return "not tested", {}
    hit_cap = ~ok
    eff = np.where(ok, its, np.inf)
    med = float(np.median(eff))
    stats = {"cap_fraction": float(np.mean(hit_cap)), "median_converged_iter": med,
             "within_fraction": float(np.mean(ok & (its <= within)))}
    if not math.isfinite(med):
        return "disagree", stats
    if med <= within and stats["cap_fraction"] <= 0.1:
        return "agree", stats
    return "partly", stats


def settle_slot(objectives: Sequence[float], rel: float = 0.05) -> int | None:
    """The first slot from which every slot's converged objective stays within ``rel``
    (of max(|J|, 1 J)) of the previous slot's; None if it never settles."""
    j = np.asarray(objectives, dtype=float)
    if j.size < 2:
        return None
    jumps = np.abs(np.diff(j)) > rel * np.maximum(np.abs(j[1:]), 1.0)
    if not jumps.any():
        return 0
    last = int(np.nonzero(jumps)[0][-1]) + 1  # slot index of the last jump
    return last if last < j.size - 1 else None


def closeness_verdict(value: float, reference: float, agree_rel: float = 0.05,
                      partly_rel: float = 0.15) -> str:
    """agree if |value - reference| <= agree_rel |reference|, partly within partly_rel."""
    gap = abs(value - reference) / max(abs(reference), 1.0)
    return verdict_of(gap <= agree_rel, partly=gap <= partly_rel)


def beyond_spread(values: Sequence[float], reference: float) -> int:
    """+1 if mean - std > reference, -1 if mean + std < reference, 0 inside the spread
    (the sample standard deviation; 0 for a single value)."""
    v = np.asarray(values, dtype=float)
    mean = float(np.mean(v))
    std = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    if mean - std > reference:
        return 1
    if mean + std < reference:
        return -1
    return 0


def online_offline_verdict(online_obj: Sequence[float], offline_obj: float,
                           online_energy: Sequence[float], offline_energy: float,
                           online_disguise: Sequence[float], offline_disguise: float,
                           near_rel: float = 0.15) -> str:
    """The paper: offline (perfect knowledge) is better, online nearly as good, with
    slightly more energy and slightly less disguise. disagree when the offline objective
    is not below the online one beyond the spread of the online seeds; agree when it is,
    the gap is within ``near_rel`` of |offline|, and both the energy and the disguise
    differ in the stated direction beyond the spread; partly otherwise."""
    better = beyond_spread(online_obj, offline_obj) > 0
    if not better:
        return "disagree"
    near = (float(np.mean(online_obj)) - offline_obj) <= near_rel * max(abs(offline_obj), 1.0)
    more_e = beyond_spread(online_energy, offline_energy) > 0
    less_d = beyond_spread(online_disguise, offline_disguise) < 0
    return verdict_of(near and more_e and less_d, partly=True)


def trend_verdict(amplitude: Sequence[float], frequency: Sequence[float],
                  baseline_amplitude: float, baseline_frequency: float) -> str:
    """Fig. 11: altitude varies more and more often as mu2 rises (``amplitude`` and
    ``frequency`` ordered by rising mu2), and more than the no-disguise baseline at the
    top. agree when amplitude and frequency both rise and the top exceeds the baseline
    in both; disagree when neither rises or the baseline exceeds the top in both;
    partly otherwise."""
    a, f = np.asarray(amplitude, float), np.asarray(frequency, float)
    a_up, f_up = bool(np.all(np.diff(a) > 0)), bool(np.all(np.diff(f) > 0))
    over_a, over_f = a[-1] > baseline_amplitude, f[-1] > baseline_frequency
    if (not a_up and not f_up) or (baseline_amplitude > a[-1] and baseline_frequency > f[-1]):
        return "disagree"
    return verdict_of(a_up and f_up and over_a and over_f, partly=True)


def plateau_verdict(disguise: Sequence[float], energy: Sequence[float], threshold: float,
                    rel: float = 0.02) -> tuple[str, dict[str, Any]]:
    """"Energy stops growing once the disguise passes ``threshold``": among the points
    at or past it (at least 2 needed, else not tested), the energy spread is within
    ``rel`` of their mean energy."""
    d, e = np.asarray(disguise, float), np.asarray(energy, float)
    past = d >= threshold
    order = np.argsort(d)
    info = {"points_past": int(past.sum()),
            "monotone": bool(np.all(np.diff(e[order]) >= 0))}
    if past.sum() < 2:
        return "not tested", info
    spread = float(np.ptp(e[past]))
    info["energy_spread_past_J"] = spread
    return verdict_of(spread <= rel * float(np.mean(e[past]))), info
