"""A forecast for a target that weaves faster than the monitor can follow: its mean
course (a straight line at its mean velocity), reached from the filter's state with a
time constant. Pure computation."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from planner.envelope import lateral_limit_m_s2
from planner.filter_models import VEL
from planner.kalman import KalmanPredictor, UpdateResult, UpdateStatus
from planner.settings import FixedWingSettings
from planner.types import TargetForecast, TargetObservation

SETTLED_M2_S2 = 1.0  # the filter's velocity variance below which the course is averaged
REVERSAL_M_S = 1.0  # a crossing of the course counts once this far to the other side


@dataclass(frozen=True)
class MeanCourseTuning:
    """``reversion_s`` 0 turns the mean course off (the filter's own forecast)."""

    reversion_s: float = 0.0  # the forecast reaches the mean course with this time constant
    mean_tau_s: float = 10.0  # the course fit forgets the track with this time constant
    # straightness |course velocity| / mean speed: below ``straight_lo`` (a turn, an
    # orbit) no mean course, above ``straight_hi`` (straight or weaving) the full one
    straight_lo: float = 0.85
    straight_hi: float = 0.95
    # The monitor's own lateral acceleration: a weave whose peak lateral acceleration is
    # below half of it is followed (no mean course), above it the mean course in full.
    monitor_accel_m_s2: float = 2.0
    ramp_s: float = 5.0  # the weight moves from 0 to 1 (or back) over this long

    def __post_init__(self) -> None:
        for name, lo in (("reversion_s", 0.0), ("mean_tau_s", None),
                         ("monitor_accel_m_s2", None), ("ramp_s", None)):
            value = getattr(self, name)
            if not math.isfinite(value) or (value < 0 if lo is not None else value <= 0):
                raise ValueError(f"{name} must be finite and {'>=' if lo is not None else '>'} 0")
        if not 0.0 <= self.straight_lo < self.straight_hi <= 1.0:
            raise ValueError("need 0 <= straight_lo < straight_hi <= 1")


class CourseFit:
    """The mean course as a straight line p(t) = a + b (t - now), least squares over the
    filter's positions with exponential forgetting (time constant ``tau_s``), kept as
    moment sums re-centred on the newest sample; the residual is the weave about it."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        self.s0 = self.s1 = self.s2 = 0.0  # sum w, w t, w t^2 (t relative to the newest)
        self.sp = np.zeros(2)  # sum w p
        self.stp = np.zeros(2)  # sum w t p
        self.spp = 0.0  # sum w |p|^2
        self._line: tuple[np.ndarray, np.ndarray] | None = None

    def add(self, dt: float, p: np.ndarray) -> None:
        keep = math.exp(-dt / self.tau_s)
        # shift the time origin to the new sample (t -> t - dt), then forget
        self.s2 = keep * (self.s2 - 2.0 * dt * self.s1 + dt * dt * self.s0)
        self.s1 = keep * (self.s1 - dt * self.s0)
        self.stp = keep * (self.stp - dt * self.sp)
        self.s0, self.sp, self.spp = keep * self.s0, keep * self.sp, keep * self.spp
        self.s0 += 1.0
        self.sp = self.sp + p
        self.spp += float(p @ p)
        self._line = self._solve()

    def line(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(a, b): the course's point now and its velocity; None while it is undefined."""
        return self._line

    def _solve(self) -> tuple[np.ndarray, np.ndarray] | None:
        det = self.s0 * self.s2 - self.s1 * self.s1
        if self.s0 < 3.0 or det <= 1e-9 * max(self.s0 * self.s2, 1e-12):
            return None
        a = (self.s2 * self.sp - self.s1 * self.stp) / det
        b = (self.s0 * self.stp - self.s1 * self.sp) / det
        return a, b

    def residual_rms_m(self) -> float:
        fit = self.line()
        if fit is None:
            return 0.0
        a, b = fit
        ss = self.spp - float(a @ self.sp) - float(b @ self.stp)  # normal equations
        return math.sqrt(max(ss, 0.0) / self.s0)


class MeanCoursePredictor:
    """Wraps a Kalman predictor: ``update`` feeds it and the mean course (``CourseFit``,
    the mean speed, the velocity's spread about the course's); ``forecast`` blends the
    filter's forecast towards that course."""

    def __init__(self, inner: KalmanPredictor, tuning: MeanCourseTuning) -> None:
        self.inner = inner
        self.course = tuning
        self.enabled = True  # False: the course is fitted, the forecast is the filter's
        self._clear()

    def _clear(self) -> None:
        self._fit = CourseFit(self.course.mean_tau_s)
        self._mean_speed = 0.0
        self._dev_v2 = 0.0  # mean squared velocity about the course's, m^2/s^2
        self._age_s = 0.0  # how long the course has been fitted
        self._side = 0  # the side the velocity last crossed to, about the course's
        self._reversals: deque[float] = deque()  # times it crossed from one to the other
        self._weight = 0.0
        self._t: float | None = None

    def __getattr__(self, name: str):  # the wrapped filter's state and tuning
        return getattr(self.inner, name)

    @property
    def ready(self) -> bool:
        return self.inner.ready

    def reset(self) -> None:
        self.inner.reset()
        self._clear()

    def update(self, obs: TargetObservation, now_s: float | None = None) -> UpdateResult:
        result = self.inner.update(obs, now_s)
        if not result.used:
            return result
        pos, vel = self.inner.estimate()
        p, v = np.asarray(pos[:2], float), np.asarray(vel[:2], float)
        t = float(self.inner.last_t_s)
        settled = float(np.max(np.diag(self.inner.covariance())[VEL][:2])) < SETTLED_M2_S2
        if result.status is not UpdateStatus.ACCEPTED or not settled:
            self._clear()  # a new or unsettled filter: start the course again
        elif self._t is None:
            self._fit.add(0.0, p)
            self._mean_speed = float(np.hypot(*v))
        else:
            dt = max(t - self._t, 1e-3)
            k = 1.0 - math.exp(-dt / self.course.mean_tau_s)
            self._fit.add(dt, p)
            self._age_s += dt
            self._mean_speed += k * (float(np.hypot(*v)) - self._mean_speed)
            fit = self._fit.line()
            if fit is not None:
                self._dev_v2 += k * (float(np.sum((v - fit[1]) ** 2)) - self._dev_v2)
                self._count_reversal(t, v, fit[1])
            step = dt / self.course.ramp_s
            self._weight += float(np.clip(self._target_weight() - self._weight, -step, step))
        self._t = t
        return result

    def _count_reversal(self, t: float, v: np.ndarray, course_v: np.ndarray) -> None:
        """A weave crosses its course's velocity from side to side; a turn leaves it
        to one side: count the crossings beyond REVERSAL_M_S of the last window."""
        speed = float(np.hypot(*course_v))
        if speed < 1e-6:
            return
        lateral = float(course_v[0] * v[1] - course_v[1] * v[0]) / speed
        side = 1 if lateral > REVERSAL_M_S else -1 if lateral < -REVERSAL_M_S else 0
        if side and side != self._side:
            if self._side:
                self._reversals.append(t)
            self._side = side
        while self._reversals and t - self._reversals[0] > 1.5 * self.course.mean_tau_s:
            self._reversals.popleft()

    def weaving(self) -> bool:
        """The velocity has crossed the course's from side to side twice in the last
        1.5 mean_tau_s: a weave, not a turn (one crossing at most)."""
        return len(self._reversals) >= 2

    def straightness(self) -> float:
        """|course velocity| / mean speed, 1 on a straight course (nan while unknown)."""
        fit = self._fit.line()
        if fit is None:
            return math.nan
        if self._mean_speed < 1e-6:
            return 0.0
        return min(float(np.hypot(*fit[1])) / self._mean_speed, 1.0)

    def spread_m(self) -> float:
        """The RMS horizontal offset of the target from its mean course, m."""
        return self._fit.residual_rms_m()

    def weave_accel_m_s2(self) -> float:
        """The weave's peak lateral acceleration, m/s^2: sqrt 2 omega^2 A_rms of a sinusoid
        about the course, omega = (its velocity's RMS) / (its offset's RMS)."""
        spread = self.spread_m()
        filled = max(-math.expm1(-self._age_s / self.course.mean_tau_s), 1e-9)
        dev2 = max(self._dev_v2, 0.0) / filled  # the average started at 0
        return math.sqrt(2.0) * dev2 / spread if spread > 1e-6 else 0.0

    def weight(self) -> float:
        """How far the forecast goes to the mean course: 0 (the filter's) to 1, moving
        at most 1 / ramp_s per second (a sudden switch makes a plan jump)."""
        return self._weight

    def _target_weight(self) -> float:
        c = self.course
        s = self.straightness()
        if c.reversion_s <= 0 or not math.isfinite(s):
            return 0.0
        straight = (s - c.straight_lo) / (c.straight_hi - c.straight_lo)
        half = 0.5 * c.monitor_accel_m_s2
        unfollowable = (self.weave_accel_m_s2() - half) / half
        warm = self._age_s / c.mean_tau_s  # the fit holds a mean_tau_s of history
        if not self.weaving():
            return 0.0
        return float(np.clip(min(straight, unfollowable, warm), 0.0, 1.0))

    def forecast(self, t_s: float, slot_s: float, steps: int) -> TargetForecast:
        fc = self.inner.forecast(t_s, slot_s, steps)
        w = self.weight()
        fit = self._fit.line()
        if not self.enabled or w <= 0.0 or fit is None or self._t is None:
            return fc
        course_p, course_v = fit
        pos, vel = self.inner.estimate()
        tau = self.course.reversion_s
        lead = np.maximum(np.asarray(fc.t_s, dtype=float) - self._t, 0.0)[:, None]
        fade = np.exp(-lead / tau)
        # velocity back to the course's over tau, the offset from the course with it
        flown = np.asarray(pos[:2], float) + course_v * lead + \
            (np.asarray(vel[:2], float) - course_v) * tau * (1.0 - fade)
        course = course_p + course_v * lead
        target = course + (flown - course) * fade
        position = np.array(fc.position_m, dtype=float, copy=True)
        position[:, :2] += w * (target - position[:, :2])
        # sigma stays the filter's: a margin of the weave's spread would shrink the
        # daemon's band to a point that TECS cannot hold along the path (measured)
        return replace(fc, position_m=position)


def monitor_lateral_m_s2(airframe: FixedWingSettings) -> float:
    """The lateral acceleration the planner gives the monitor: the bank limit's with the
    fixed-wing envelope, else the isotropic a_max."""
    if airframe.accel_model == "fixed-wing":
        return float(lateral_limit_m_s2(airframe))
    return float(airframe.a_max_m_s2)
