"""Figures of a mission and of the paper's experiments. Pure: every function builds and
returns a ``matplotlib.figure.Figure`` (Agg canvas, no pyplot global state, no files);
the caller saves it (``fig.savefig(path)``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from planner.scenarios import Scenario
from planner.summary import per_slot
from planner.types import MissionLog
from service.extras import MissingExtra

try:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
except ImportError as exc:  # a flight computer's install goes without matplotlib
    raise MissingExtra.of("matplotlib", "plots") from exc

J_PER_WH = 3600.0


def _figure(width: float = 7.0, height: float = 5.0) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def trajectory_3d(logs: Mapping[str, MissionLog] | MissionLog, title: str = "3-D trajectory",
                  target_label: str = "target") -> Figure:
    """3-D trajectories of one or several missions with the (first mission's) true target."""
    if isinstance(logs, MissionLog):
        logs = {"monitor": logs}
    fig = _figure(7.5, 6.0)
    ax = fig.add_subplot(projection="3d")
    first = next(iter(logs.values()))
    tgt = first.target_m
    ax.plot(tgt[:, 0], tgt[:, 1], tgt[:, 2], "k--", lw=1.5, label=target_label)
    for label, log in logs.items():
        p = log.position_m
        ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.2, label=label)
        ax.scatter(p[:1, 0], p[:1, 1], p[:1, 2], s=15)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    return fig


def relative_2d(log: MissionLog, d_min_m: float, d_max_m: float,
                title: str = "Monitor in the target's frame (Fig. 9)") -> Figure:
    """Horizontal offset of the monitor from the target, (x - b_x, y - b_y), coloured by time."""
    fig = _figure(6.5, 6.0)
    ax = fig.add_subplot()
    rel = log.position_m - log.target_m
    sc = ax.scatter(rel[:, 0], rel[:, 1], c=log.t_s, s=8, cmap="viridis")
    ax.plot(rel[:, 0], rel[:, 1], lw=0.6, color="0.5")
    ax.plot([0.0], [0.0], "gD", ms=9, label="target")
    theta = np.linspace(0.0, 2 * np.pi, 200)
    for radius, style, name in ((d_min_m, ":", "d_min"), (d_max_m, "--", "d_max")):
        ax.plot(radius * np.cos(theta), radius * np.sin(theta), "r" + style, lw=1,
                label=f"{name} = {radius:g} m (3-D bound at equal altitude)")
    fig.colorbar(sc, ax=ax, label="t (s)")
    ax.set_aspect("equal")
    ax.set_xlabel("x - b_x (m)")
    ax.set_ylabel("y - b_y (m)")
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)
    return fig


def battery(log: MissionLog, reserve_j: float, capacity_j: float,
            title: str = "Battery with and without harvesting (Fig. 10)") -> Figure:
    """Battery energy (Wh) with and without solar harvesting, the reserve and empty lines."""
    fig = _figure(7.0, 4.5)
    ax = fig.add_subplot()
    ax.plot(log.t_s, log.battery_j / J_PER_WH, lw=1.5, label="with harvesting (W/EH)")
    ax.plot(log.t_s, log.battery_no_harvest_j / J_PER_WH, lw=1.5,
            label="without harvesting (W/O EH)")
    ax.axhline(reserve_j / J_PER_WH, color="r", ls="--", lw=1,
               label=f"reserve (1 - eta0) E0 = {reserve_j:.0f} J")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhline(capacity_j / J_PER_WH, color="0.5", ls=":", lw=1, label="E0")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("battery (Wh)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig


def per_slot_metrics(log: MissionLog, scenario: Scenario, airframe: str = "fixed-wing",
                     mu: tuple[float, float] | None = None,
                     title: str = "Per-slot objective, energy and disguise") -> Figure:
    """Per-slot exact energy P_k delta, disguise f_k, and objective (P_k - f_k) delta."""
    s = per_slot(log, scenario, airframe, mu)
    fig = _figure(7.0, 7.0)
    axes = fig.subplots(3, 1, sharex=True)
    axes[0].plot(s["t_s"], s["objective_j"], "r")
    axes[0].set_ylabel("(P - f) delta (J)")
    axes[1].plot(s["t_s"], s["energy_j"], "b")
    axes[1].set_ylabel("P delta (J)")
    axes[2].plot(s["t_s"], s["disguise_m2"], "k")
    axes[2].set_ylabel("f (m^2)")
    axes[2].set_xlabel("t (s)")
    axes[0].set_title(title)
    return fig


# --- helpers for the experiments ---------------------------------------------------------

def convergence(histories: Mapping[str, Sequence[float]], title: str,
                ylabel: str = "objective (J)") -> Figure:
    """SCA objective per iteration, one curve per label (Fig. 4 / 14)."""
    fig = _figure(7.0, 4.5)
    ax = fig.add_subplot()
    for label, hist in histories.items():
        ax.plot(np.arange(1, len(hist) + 1), hist, marker="o", ms=3, label=label)
    ax.set_xlabel("SCA iteration")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig


def convergence_panels(panels: Mapping[str, Mapping[str, Sequence[float]]], title: str) -> Figure:
    """Several convergence panels side by side (e.g. one per slot, curves per quantity)."""
    fig = _figure(4.0 * max(len(panels), 1), 4.0)
    axes = np.atleast_1d(fig.subplots(1, max(len(panels), 1)))
    for ax, (name, curves) in zip(axes, panels.items(), strict=False):
        for label, hist in curves.items():
            ax.plot(np.arange(1, len(hist) + 1), hist, marker="o", ms=3, label=label)
        ax.set_title(name)
        ax.set_xlabel("SCA iteration")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def planned_paths(logs: Mapping[str, MissionLog], title: str, every: int = 10) -> Figure:
    """Horizontal view of the flown path and of the L-step plan made at every ``every``-th
    slot (Fig. 7), one panel per mission."""
    fig = _figure(5.5 * max(len(logs), 1), 4.5)
    axes = np.atleast_1d(fig.subplots(1, max(len(logs), 1)))
    for ax, (name, log) in zip(axes, logs.items(), strict=False):
        ax.plot(log.target_m[:, 0], log.target_m[:, 1], "ko", ms=2, label="target")
        for k in range(0, len(log.results), max(int(every), 1)):
            p = log.results[k].plan.position_m
            ax.plot(p[:, 0], p[:, 1], lw=0.7, alpha=0.7)
        ax.plot(log.position_m[:, 0], log.position_m[:, 1], "g", lw=2, label="flown")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_title(name)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def grouped_bars(values: Mapping[str, Mapping[str, float]], title: str, ylabel: str) -> Figure:
    """Bars: one group per outer key (a scheme), one bar per inner key (a metric)."""
    fig = _figure(8.0, 4.5)
    ax = fig.add_subplot()
    groups = list(values)
    metrics = sorted({m for inner in values.values() for m in inner})
    width = 0.8 / max(len(metrics), 1)
    x = np.arange(len(groups))
    for i, metric in enumerate(metrics):
        heights = [values[g].get(metric, np.nan) for g in groups]
        ax.bar(x + (i - (len(metrics) - 1) / 2) * width, heights, width, label=metric)
    ax.set_xticks(x, groups, rotation=15)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.legend(fontsize=8)
    return fig


def pareto(fronts: Mapping[str, tuple[Sequence[float], Sequence[float], Sequence[str]]],
           title: str = "Energy vs disguise, mu1 + mu2 = 1 (Fig. 19)") -> Figure:
    """Energy (J) against the disguise measure (m^2), one labelled curve per airframe."""
    fig = _figure(7.0, 5.0)
    ax = fig.add_subplot()
    for label, (disguise, energy, tags) in fronts.items():
        order = np.argsort(disguise)
        d = np.asarray(disguise)[order]
        e = np.asarray(energy)[order]
        ax.plot(d, e, marker="o", label=label)
        for xi, yi, tag in zip(d, e, np.asarray(tags)[order], strict=True):
            ax.annotate(tag, (xi, yi), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("disguise measure sum f (m^2)")
    ax.set_ylabel("propulsion energy (J)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig


def batteries(logs: Mapping[str, MissionLog], reserve_j: float, title: str) -> Figure:
    """Battery traces (Wh) of several missions, with and without harvesting (Fig. 22)."""
    fig = _figure(7.0, 4.5)
    ax = fig.add_subplot()
    for label, log in logs.items():
        line, = ax.plot(log.t_s, log.battery_j / J_PER_WH, label=f"{label} W/EH")
        ax.plot(log.t_s, log.battery_no_harvest_j / J_PER_WH, ls="--", color=line.get_color(),
                label=f"{label} W/O EH")
    ax.axhline(reserve_j / J_PER_WH, color="r", ls=":", lw=1, label="reserve")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("battery (Wh)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig
