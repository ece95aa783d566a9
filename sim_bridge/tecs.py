"""The simulated autopilot's total-energy controller (TECS): height and airspeed
demands -> pitch and throttle demands, after ArduPilot's AP_TECS.cpp (docs/simulator.md,
*Guidance*)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class TecsParams:
    """The TECS tuning in SI units; the defaults are ArduPlane's (AP_TECS.cpp var_info,
    ArduPlane/Parameters.cpp, Tools/autotest/models/plane.parm)."""

    climb_max_m_s: float = 5.0  # TECS_CLMB_MAX
    sink_min_m_s: float = 2.0  # TECS_SINK_MIN
    sink_max_m_s: float = 5.0  # TECS_SINK_MAX
    time_const_s: float = 5.0  # TECS_TIME_CONST
    thr_damp: float = 0.5  # TECS_THR_DAMP
    integ_gain: float = 0.3  # TECS_INTEG_GAIN
    vert_acc_m_s2: float = 7.0  # TECS_VERT_ACC
    spd_omega: float = 2.0  # TECS_SPD_OMEGA, rad/s
    roll_comp: float = 10.0  # TECS_RLL2THR
    spd_weight: float = 1.0  # TECS_SPDWEIGHT
    ptch_damp: float = 0.3  # TECS_PTCH_DAMP
    hgt_dem_tconst_s: float = 3.0  # TECS_HDEM_TCONST
    pitch_max_rad: float = math.radians(15.0)  # TECS_PITCH_MAX (15), within PTCH_LIM_MAX
    pitch_min_rad: float = math.radians(-20.0)  # TECS_PITCH_MIN 0: PTCH_LIM_MIN_DEG
    throttle_cruise: float = 0.5  # TRIM_THROTTLE 50 (plane.parm)
    throttle_max: float = 1.0  # THR_MAX 100
    throttle_min: float = 0.0  # THR_MIN 0
    throttle_slew_per_s: float = 1.0  # THR_SLEWRATE 100 %/s
    airspeed_min_m_s: float = 10.0  # EAS, AIRSPEED_MIN
    airspeed_cruise_m_s: float = 22.0  # EAS, AIRSPEED_CRUISE
    airspeed_max_m_s: float = 30.0  # EAS, AIRSPEED_MAX
    stall_prevention: bool = True  # STALL_PREVENTION: TAS_min scales with sqrt(n)


@dataclass(frozen=True)
class TecsInput:
    """One sample of what TECS reads (the autopilot's estimates)."""

    height_m: float
    climb_rate_m_s: float
    eas_m_s: float  # the airspeed sensor's equivalent airspeed
    eas2tas: float
    vel_dot_m_s2: float  # along-track acceleration (the IMU's x axis)
    roll_rad: float
    load_factor: float
    hgt_dem_m: float
    eas_dem_m_s: float
    takeoff: bool = False  # flight stage TAKEOFF: speed priority, full throttle


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class AirspeedFilter:
    """The autopilot's airspeed reading: sampled at 10 Hz, the differential pressure
    (proportional to EAS^2) through the IIR 0.7 / 0.3 of libraries/AP_Airspeed/
    AP_Airspeed.cpp (a 0.28 s time constant). TECS and VFR_HUD see this value."""

    PERIOD_S = 0.1
    KEEP = 0.7

    def __init__(self) -> None:
        self._pressure: float | None = None
        self._t_next = -math.inf

    def update(self, t_s: float, eas_m_s: float) -> float:
        if not math.isfinite(eas_m_s):
            return self.value
        if self._pressure is None or t_s - self._t_next > 1.0:
            self._pressure, self._t_next = eas_m_s * eas_m_s, t_s
        if t_s >= self._t_next - 1e-9:
            self._pressure = self.KEEP * self._pressure + (1 - self.KEEP) * eas_m_s * eas_m_s
            self._t_next += self.PERIOD_S
        return self.value

    @property
    def value(self) -> float:
        return math.nan if self._pressure is None else math.sqrt(max(self._pressure, 0.0))


class Tecs:
    """ArduPilot's TECS in one ``update`` per control step; ``reset`` on (re)entry."""

    def __init__(self, params: TecsParams | None = None) -> None:
        self.params = params or TecsParams()
        self._ready = False
        self.pitch_dem_rad = 0.0
        self.throttle_dem = self.params.throttle_cruise

    def reset(self) -> None:
        self._ready = False

    @property
    def ready(self) -> bool:
        return self._ready

    @property
    def underspeed(self) -> bool:
        return self._ready and self._underspeed

    @property
    def bad_descent(self) -> bool:
        return self._ready and self._bad_descent

    @property
    def speed_demand_tas_m_s(self) -> float:
        """The rate-limited true-airspeed demand TECS flies now."""
        return self._tas_dem_adj if self._ready else math.nan

    def _start(self, x: TecsInput, pitch_rad: float, p: TecsParams) -> None:
        self._tas = max(x.eas_m_s * x.eas2tas, 3.0)
        self._integ_dtas = 0.0
        self._vdot_window: deque[float] = deque([x.vel_dot_m_s2] * 5, maxlen=5)
        self._vel_dot = self._vel_dot_lpf = x.vel_dot_m_s2
        self._tas_dem_adj = self._tas
        self._tas_rate_dem = self._tas_rate_dem_lpf = 0.0
        self._tas_max = p.airspeed_max_m_s * x.eas2tas
        self._hgt_in_prev = self._hgt_ltd = self._hgt_lpf = self._hgt_dem = x.height_m
        self._hgt_dem_prev = x.height_m
        self._hgt_in = x.height_m
        self._hgt_rate_dem = 0.0
        self._climb_scaler = self._sink_scaler = 1.0
        self._integ_thr = 0.0
        self._integ_seb = self._integ_ke = 0.0
        self._ste_dot_err_last = 0.0
        self._last_thr = p.throttle_cruise
        self._last_pitch = pitch_rad
        self._pitch_unc = pitch_rad
        self._thr_clip = 0  # -1 min, 0 none, 1 max
        self._seb_clip = 0
        self._underspeed = False
        self._underspeed_t = 0.0
        self._bad_descent = False
        self._ste_err = 0.0
        self._t = 0.0
        self._ready = True

    def trim(self, x: TecsInput, pitch_rad: float, throttle: float) -> None:
        """Start in steady flight at ``x``: the integrators hold the throttle and pitch
        now flown, as after a long cruise (the feed-forward assumes TRIM_THROTTLE)."""
        p = self.params
        self._start(x, pitch_rad, p)
        self._integ_thr = _clip(throttle - p.throttle_cruise, -0.5, 0.5)
        self._integ_seb = pitch_rad * self._tas * GRAVITY_M_S2
        self.pitch_dem_rad, self.throttle_dem = pitch_rad, throttle

    def update(self, x: TecsInput, dt: float, pitch_rad: float) -> tuple[float, float]:
        """(pitch demand rad, throttle demand 0..1) after ``dt`` s; ``pitch_rad`` the
        attitude now (used on a reset)."""
        p = self.params
        g = GRAVITY_M_S2
        if not self._ready or dt > 1.0:
            self._start(x, pitch_rad, p)
        dt = max(dt, 1e-3)
        self._t += dt
        tc = max(p.time_const_s, 0.1)
        # speed estimate: 5-point average of the acceleration, 2nd-order complementary
        self._vdot_window.append(x.vel_dot_m_s2)
        self._vel_dot = sum(self._vdot_window) / len(self._vdot_window)
        a = dt / (dt + tc)
        self._vel_dot_lpf += a * (self._vel_dot - self._vel_dot_lpf)
        e2t = x.eas2tas
        aspd_err = x.eas_m_s * e2t - self._tas
        self._integ_dtas += aspd_err * p.spd_omega ** 2 * dt
        self._tas += (self._integ_dtas + self._vel_dot + aspd_err * p.spd_omega * 1.4142) * dt
        self._tas = max(self._tas, 3.0)
        tas = self._tas
        # energy-rate limits and the true-airspeed limits
        climb_lim = p.climb_max_m_s * self._climb_scaler
        sink_lim = p.sink_max_m_s * self._sink_scaler
        ste_dot_max, ste_dot_min = climb_lim * g, -p.sink_min_m_s * g
        ste_dot_neg_max = -p.sink_max_m_s * g
        v_min_floor = p.airspeed_min_m_s * e2t
        if self._thr_clip == 1:  # wind the upper limit down while throttle is saturated
            self._tas_max += dt * 0.5 * ste_dot_min / max(tas, v_min_floor)
            self._tas_max = max(self._tas_max, p.airspeed_cruise_m_s * e2t)
        else:
            self._tas_max += dt * 0.5 * ste_dot_max / max(tas, v_min_floor)
        self._tas_max = min(self._tas_max, p.airspeed_max_m_s * e2t)
        tas_min = v_min_floor
        if p.stall_prevention:
            tas_min *= math.sqrt(max(x.load_factor, 1.0))
        self._tas_max = max(self._tas_max, tas_min)
        # speed demand, rate-limited by the energy the aircraft can gain or shed
        tas_dem = x.eas_dem_m_s * e2t
        if self._underspeed or self._bad_descent:
            tas_dem = tas_min
        tas_dem = _clip(tas_dem, tas_min, self._tas_max)
        tas_cruise = p.airspeed_cruise_m_s * e2t
        rate_max = 0.5 * ste_dot_max / tas
        neg_max = 0.9 * ste_dot_neg_max / self._tas_max
        neg_cruise = 0.9 * ste_dot_min / tas_cruise
        if abs(self._tas_max - tas_cruise) < 1e-6:
            rate_min = neg_cruise
        else:
            f = _clip((tas - tas_cruise) / (self._tas_max - tas_cruise), 0.0, 1.0)
            rate_min = neg_cruise + f * (neg_max - neg_cruise)
        prev = self._tas_dem_adj
        step = tas_dem - prev
        if step > rate_max * dt:
            self._tas_dem_adj, self._tas_rate_dem = prev + rate_max * dt, rate_max
        elif step < rate_min * dt:
            self._tas_dem_adj, self._tas_rate_dem = prev + rate_min * dt, rate_min
        else:
            self._tas_dem_adj, self._tas_rate_dem = tas_dem, step / dt
        a = dt / (dt + tc)
        self._tas_rate_dem_lpf += a * (self._tas_rate_dem - self._tas_rate_dem_lpf)
        self._tas_dem_adj = _clip(self._tas_dem_adj, tas_min, self._tas_max)
        # height demand: held while saturated, 2-point average, slew, first-order lag
        climb_cond = (self._pitch_unc > p.pitch_max_rad or self._thr_clip == 1) \
            and not x.takeoff
        sink_cond = self._pitch_unc < p.pitch_min_rad or self._thr_clip == -1
        if (climb_cond and x.hgt_dem_m > self._hgt_in_prev) or (
                sink_cond and x.hgt_dem_m < self._hgt_in_prev):
            hgt_in = self._hgt_in_prev
        else:
            hgt_in = x.hgt_dem_m
        hgt_avg = 0.5 * (hgt_in + self._hgt_in_prev)
        self._hgt_in_prev = hgt_in
        self._hgt_ltd += _clip(hgt_avg - self._hgt_ltd, -sink_lim * dt, climb_lim * dt)
        hdem_tc = max(p.hgt_dem_tconst_s, dt)
        coef = min(dt / (dt + hdem_tc), 1.0)
        self._hgt_rate_dem = (self._hgt_ltd - self._hgt_lpf) / hdem_tc
        self._hgt_lpf = self._hgt_ltd * coef + (1.0 - coef) * self._hgt_lpf
        self._hgt_dem = self._hgt_lpf
        climb_cond = self._pitch_unc > p.pitch_max_rad or self._seb_clip == 1 or \
            self._thr_clip == 1
        sink_cond = self._pitch_unc < p.pitch_min_rad or self._seb_clip == -1 or \
            self._thr_clip == -1
        alpha = dt / max(dt + hdem_tc, dt)
        if climb_cond and self._hgt_dem > self._hgt_dem_prev:
            self._climb_scaler *= 1.0 - alpha
        elif sink_cond and self._hgt_dem < self._hgt_dem_prev:
            self._sink_scaler *= 1.0 - alpha
        else:
            self._climb_scaler += alpha * (1.0 - self._climb_scaler)
            self._sink_scaler += alpha * (1.0 - self._sink_scaler)
        self._hgt_dem_prev = self._hgt_dem
        # underspeed: full throttle and speed priority until 15 % above the minimum
        if self._underspeed and tas >= 1.15 * tas_min and self._t - self._underspeed_t > 3.0:
            self._underspeed = False
        if (tas < 0.9 * tas_min and self.throttle_dem >= 0.95 * p.throttle_max) or (
                self._underspeed and x.height_m < self._hgt_dem):
            self._underspeed = True
            if tas < 0.9 * tas_min:
                self._underspeed_t = self._t
        else:
            self._underspeed = False
        # specific energies and their rates (speed rates high-passed as in AP_TECS)
        spe_dem, ske_dem = self._hgt_dem * g, 0.5 * self._tas_dem_adj ** 2
        ske_dot_dem = tas * (self._tas_rate_dem - self._tas_rate_dem_lpf)
        spe_est, ske_est = x.height_m * g, 0.5 * tas * tas
        spe_dot = x.climb_rate_m_s * g
        ske_dot = tas * (self._vel_dot - self._vel_dot_lpf)
        pitch = self._pitch(p, dt, tc, tas, spe_dem, ske_dem, spe_est, ske_est, spe_dot,
                            ske_dot, x.takeoff)
        thr = self._throttle(p, dt, tc, tas, tas_min, x.roll_rad, spe_dem, ske_dem,
                             spe_est, ske_est, spe_dot, ske_dot, ske_dot_dem, ste_dot_min,
                             ste_dot_max)
        if x.takeoff:  # AP_TECS: full throttle through the climb-out
            thr = p.throttle_max
        # AP_TECS.cpp _detect_bad_descent: an unreachable speed demand (energy short by
        # more than 200 J/kg and falling at >= 90 % throttle) drops it to TAS_min
        ste_dot = spe_dot + ske_dot
        self._bad_descent = not self._underspeed and (
            (self._ste_err > 200.0 and ste_dot < 0.0 and thr >= 0.9 * p.throttle_max)
            or (self._bad_descent and self._ste_err > 0.0))
        self.pitch_dem_rad, self.throttle_dem = pitch, thr
        return pitch, thr

    def _pitch(self, p: TecsParams, dt: float, tc: float, tas: float, spe_dem: float,
               ske_dem: float, spe_est: float, ske_est: float, spe_dot: float,
               ske_dot: float, takeoff: bool) -> float:
        g = GRAVITY_M_S2
        w_ske = 2.0 if self._underspeed or takeoff else _clip(p.spd_weight, 0.0, 2.0)
        w_spe = min(2.0 - w_ske, 1.0)
        w_ske = min(w_ske, 1.0)
        seb_err = (spe_dem * w_spe - ske_dem * w_ske) - (spe_est * w_spe - ske_est * w_ske)
        seb_dot_dem = self._hgt_rate_dem * g * w_spe + seb_err / tc
        lo, hi = -p.sink_max_m_s * g, p.climb_max_m_s * g
        self._seb_clip = 1 if seb_dot_dem > hi else -1 if seb_dot_dem < lo else 0
        seb_dot_dem = _clip(seb_dot_dem, lo, hi)
        seb_dot_err = seb_dot_dem - (spe_dot * w_spe - ske_dot * w_ske)
        total = seb_dot_dem + seb_dot_err * p.ptch_damp
        gain_inv = tas * g
        i_min = gain_inv * (p.pitch_min_rad - math.radians(5.0)) - total
        i_max = gain_inv * (p.pitch_max_rad + math.radians(5.0)) - total
        delta = _clip(seb_dot_err * p.integ_gain * dt, -0.1 * (i_max - i_min),
                      0.1 * (i_max - i_min))
        unc = (total + self._integ_seb + delta + self._integ_ke) / gain_inv
        if (unc > p.pitch_max_rad and delta > 0) or (unc < p.pitch_min_rad and delta < 0):
            fade = 1.0 - dt / (dt + tc)
            self._integ_seb *= fade
            self._integ_ke *= fade
        else:
            self._integ_seb += delta
            self._integ_ke += (ske_est - ske_dem) * w_ske * dt / tc
        self._integ_seb = _clip(self._integ_seb, i_min, i_max)
        ke_lim = 0.25 * (p.pitch_max_rad - p.pitch_min_rad) * gain_inv
        self._integ_ke = _clip(self._integ_ke, -ke_lim, ke_lim)
        self._pitch_unc = (total + self._integ_seb + self._integ_ke) / gain_inv
        pitch = _clip(self._pitch_unc, p.pitch_min_rad, p.pitch_max_rad)
        incr = dt * p.vert_acc_m_s2 / tas
        pitch = _clip(pitch, self._last_pitch - incr, self._last_pitch + incr)
        self._last_pitch = pitch
        return pitch

    def _throttle(self, p: TecsParams, dt: float, tc: float, tas: float, tas_min: float,
                  roll_rad: float, spe_dem: float, ske_dem: float, spe_est: float,
                  ske_est: float, spe_dot: float, ske_dot: float, ske_dot_dem: float,
                  ste_dot_min: float, ste_dot_max: float) -> float:
        spe_err_max = max(ske_est - 0.5 * tas_min * tas_min, 0.0)
        spe_err_min = min(ske_est - 0.5 * self._tas_max * self._tas_max, 0.0)
        spe_dot_dem = (spe_dem - spe_est) / tc
        ste_err = _clip(spe_dem - spe_est, spe_err_min, spe_err_max) + ske_dem - ske_est
        self._ste_err = ste_err
        ste_dot_dem = _clip(spe_dot_dem + ske_dot_dem, ste_dot_min, ste_dot_max)
        ste_dot_err = ste_dot_dem - spe_dot - ske_dot
        k = min(2.0 * dt, 1.0)  # the 0.5 s filter on the energy-rate error
        ste_dot_err = k * ste_dot_err + (1.0 - k) * self._ste_dot_err_last
        self._ste_dot_err_last = ste_dot_err
        thr_range = max(p.throttle_max - p.throttle_min, 1e-3)
        if self._underspeed:
            thr = 1.0
        else:
            k_thr2ste = (ste_dot_max - ste_dot_min) / thr_range
            k_ste2thr = 1.0 / (tc * k_thr2ste)
            cos2 = _clip(math.cos(roll_rad) ** 2, 0.1, 1.0)
            ste_dot_dem += p.roll_comp * (1.0 / cos2 - 1.0)
            ff = p.throttle_cruise + ste_dot_dem / k_thr2ste
            thr = (ste_err + ste_dot_err * p.thr_damp) * k_ste2thr + ff
            floor = _clip(p.throttle_min, 0.0, p.throttle_max)
            amp = 0.5 * (p.throttle_max - floor)
            i_max = _clip(p.throttle_max - thr + 0.1, -amp, amp)
            i_min = _clip(p.throttle_min - thr - 0.1, -amp, amp)
            self._integ_thr += ste_err * p.integ_gain * dt * k_ste2thr
            self._integ_thr = _clip(self._integ_thr, i_min, i_max)
            if p.throttle_slew_per_s > 0:
                incr = dt * (p.throttle_max - floor) * p.throttle_slew_per_s
                thr = _clip(thr, self._last_thr - incr, self._last_thr + incr)
                self._last_thr = thr
            thr += self._integ_thr
        self._thr_clip = 1 if thr > p.throttle_max else -1 if thr < p.throttle_min else 0
        return _clip(thr, p.throttle_min, p.throttle_max)
