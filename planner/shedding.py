"""Load shedding for the real-time planner: which grid level plans the next slot,
from the last slots' measured cost against the slot's budget (docs/planner.md)."""

from __future__ import annotations

from dataclasses import dataclass

from planner.settings import PlannerSettings


@dataclass
class LoadShedder:
    """``update`` after each warm slot; ``level`` is the grid level of the next slot."""

    stages: tuple[int, ...]  # stage count of each level (level 0 first)
    settings: PlannerSettings
    level: int = 0
    over: int = 0  # consecutive slots over the shedding threshold
    under: int = 0  # consecutive slots whose finer-grid estimate is under the threshold
    changes: int = 0
    reason: str = ""  # why the level is what it is (empty at level 0)

    @property
    def max_level(self) -> int:
        return len(self.stages) - 1

    def update(self, cost_s: float, overran: bool, budget_s: float | None) -> None:
        """Account one warm slot: its wall time ``cost_s`` and whether it ran out of
        time (deadline status or a fallback for want of time)."""
        st = self.settings
        if budget_s is None or self.max_level == 0:
            return
        if overran or cost_s > st.shed_load_fraction * budget_s:
            self.over += 1
        else:
            self.over = 0
        finer_s = (cost_s * self.stages[self.level - 1] / self.stages[self.level]
                   if self.level > 0 else cost_s)
        if self.level > 0 and not overran and finer_s < st.recover_load_fraction * budget_s:
            self.under += 1
        else:
            self.under = 0
        if self.over >= st.shed_after_slots and self.level < self.max_level:
            self.level += 1
            self.changes += 1
            self.over = self.under = 0
            self.reason = (f"load shed: {self.stages[self.level]}-stage grid (level "
                           f"{self.level}) after {st.shed_after_slots} slots over "
                           f"{st.shed_load_fraction:.0%} of the {1e3 * budget_s:.0f} ms budget")
        elif self.under >= st.recover_after_slots:
            self.level -= 1
            self.changes += 1
            self.over = self.under = 0
            self.reason = "" if self.level == 0 else (
                f"load shed: {self.stages[self.level]}-stage grid (level {self.level}), "
                f"recovering")

    def reset(self) -> None:
        self.level = self.over = self.under = 0
        self.reason = ""
