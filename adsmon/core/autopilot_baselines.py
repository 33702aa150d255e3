"""What drone autopilots do with their airspeed sensors today, behind the same interface as the EKFs.

Two baselines, written from the autopilots' public documentation, parameter files and the logic of
their source (our own code; the parameter names are theirs, with their default values):

- :class:`Px4AirspeedValidator`: PX4's ``airspeed_selector`` module, one ``AirspeedValidator``
  per sensor (``docs/en/advanced_config/airspeed_validation.md``,
  ``src/modules/airspeed_selector/``, ``src/lib/wind_estimator/``).
- :class:`ArduPilotAirspeedHealth`: ArduPilot's ``AP_Airspeed`` health checks
  (``libraries/AP_Airspeed/AP_Airspeed_Health.cpp``, ``AP_Airspeed.cpp``'s parameters).

Both judge airspeed probes only: PX4 and ArduPilot have no angle-of-attack or sideslip vane
checks. On ``alpha`` and ``beta`` they pass the probes' median through and never raise an event.
Both compare each pitot with the GPS ground velocity minus a wind estimate; where a step has no
ground velocity (NaN, or a batch without one) they run only the checks that need none (PX4: data
missing and data stuck; ArduPilot: only the no-data health, and a sensor it disabled is re-enabled
as the fall-back, as ArduPilot does when the GPS fix is lost). Neither autopilot has the
heading here: a batch carries roll and pitch only, so the wind estimators start from the ground
track (zero sideslip, no crab), and PX4's sideslip fusion (``ASPD_BETA_NOISE``, ``ASPD_BETA_GATE``)
is left out.

Events: ``isolated`` when the autopilot stops using a sensor (``detail`` says which check:
``data_missing``, ``data_stuck``, ``innovation``, ``load_factor``, ``ekf_consistency``,
``wind_max``, ``unhealthy``), ``readmitted`` when it uses it again. When no sensor is usable, the
output is the probes' median, flagged (DESIGN.md); the autopilots would fly on their synthetic
airspeed (PX4 ``ASPD_FALLBACK`` 1, ArduPilot's EKF estimate) or without airspeed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .engine import COUNT_NAMES
from .types import Event, ProbeLayout, StepBatch, StepOutputs, empty_outputs

_REJECTED_AIR = COUNT_NAMES.index("rejected_air")
_AIR_USED = COUNT_NAMES.index("air_used")
_ATTITUDE_USED = COUNT_NAMES.index("attitude_used")
_REJECTED_ATTITUDE = COUNT_NAMES.index("rejected_attitude")
_NO_GROUND_VELOCITY = COUNT_NAMES.index("air_without_ground_velocity")

#: PX4's ASPD_DO_CHECKS bits.
CHECK_MISSING, CHECK_STUCK, CHECK_INNOVATION, CHECK_LOAD_FACTOR, CHECK_FIRST_PRINCIPLE = (1, 2, 4, 8, 16)
#: ArduPilot's ARSPD_OPTIONS bits.
OPTION_DISABLE, OPTION_REENABLE, OPTION_EKF_CONSISTENCY = (1, 2, 8)
#: ``detail`` of each isolation.
DETAILS = (
    "data_missing",
    "data_stuck",
    "innovation",
    "load_factor",
    "ekf_consistency",
    "wind_max",
    "unhealthy",
)


@dataclass(frozen=True)
class Px4Config:
    """PX4 ``airspeed_selector`` parameters (defaults of ``airspeed_selector_params.yaml`` and
    ``AirspeedValidator.hpp``), SI.

    Attributes
    ----------
    tas_noise : float
        ``ASPD_TAS_NOISE`` (1.4 m/s): the wind estimator's true-airspeed measurement noise.
    tas_gate : float
        ``ASPD_TAS_GATE`` (3 SD): a TAS whose innovation exceeds this many standard deviations is
        not fused into the wind estimate.
    wind_nsd : float
        ``ASPD_WIND_NSD`` (0.1 m/s^2/sqrt(Hz)): wind process noise, added once a second.
    fs_innov : float
        ``ASPD_FS_INNOV`` (5 m/s): the innovation (|TAS - |v_ground - wind||) above which the
        exceedance is integrated.
    fs_integ : float
        ``ASPD_FS_INTEG`` (10 m): the integral of the exceedance that fails the innovation check.
    fs_t_stop : float
        ``ASPD_FS_T_STOP`` (1 s): a check failing this long invalidates the sensor.
    fs_t_start : float
        ``ASPD_FS_T_START`` (-1 s): checks passing this long re-validate it; negative: never in
        flight.
    do_checks : int
        ``ASPD_DO_CHECKS`` (7: data missing, data stuck, innovation). Bit 3 (8) adds the load
        factor check; bit 4, the first-principle check, needs throttle and TECS (not in a batch)
        and is not implemented.
    primary : int
        ``ASPD_PRIMARY`` (1: the first sensor).
    airspeed_stall : float
        ``FW_AIRSPD_STALL`` (7 m/s): the take-off situation ends once a sensor reads more; the
        load factor check uses it.
    data_missing_s : float
        The missing-data check: no sample for more than this (1 s).
    data_stuck_s : float
        ``DATA_STUCK_TIMEOUT`` (2 s): a reading exactly constant this long in fixed-wing flight.
    wind_settle_s : float
        No innovation check for this long after the wind estimator starts (5 s).
    fuse_period_s : float
        The wind estimator fuses a TAS at most at 10 Hz (0.1 s).
    """

    tas_noise: float = 1.4
    tas_gate: float = 3.0
    wind_nsd: float = 0.1
    fs_innov: float = 5.0
    fs_integ: float = 10.0
    fs_t_stop: float = 1.0
    fs_t_start: float = -1.0
    do_checks: int = CHECK_MISSING | CHECK_STUCK | CHECK_INNOVATION
    primary: int = 1
    airspeed_stall: float = 7.0
    data_missing_s: float = 1.0
    data_stuck_s: float = 2.0
    wind_settle_s: float = 5.0
    fuse_period_s: float = 0.1


@dataclass(frozen=True)
class ArduPilotConfig:
    """ArduPilot ``AP_Airspeed`` and EKF3 parameters (their defaults for a plane), SI.

    Attributes
    ----------
    wind_gate : float
        ``ARSPD_WIND_GATE`` (5): the EKF airspeed innovation test ratio above which a sensor's data
        is inconsistent (x0.7 for a disabled sensor to count as consistent again).
    wind_max : float
        ``ARSPD_WIND_MAX`` (0: off): |airspeed - ground speed| above this is implausible.
    options : int
        ``ARSPD_OPTIONS`` (11: bit 0 disable a failing sensor, bit 1 re-enable it once healthy,
        bit 3 use the EKF consistency check).
    primary : int
        ``ARSPD_PRIMARY`` (0: the first sensor).
    max_sensors : int
        ``AIRSPEED_MAX_SENSORS`` (2): a third pitot cannot be connected; it is never judged or used.
    check_period_s : float
        The health check runs every 200 ms.
    decay, grow : float
        ``health_probability`` filter: x0.90 per bad check, 0.98 p + 0.02 per good one.
    disable_below, reenable_above : float
        ``DISABLE_PROB_THRESH_CRIT`` (0.1) and ``RE_ENABLE_PROB_THRESH_OK`` (0.95). From 1, about
        22 bad checks (4.4 s) disable a sensor; from there, about 145 good ones (29 s) re-enable it.
    eas_noise : float
        ``EK3_EAS_M_NSE`` (1.4 m/s): the EKF's airspeed measurement noise.
    eas_gate : float
        ``EK3_EAS_I_GATE`` (400, in hundredths: 4 SD): an airspeed beyond it is not fused.
    wind_p_nse : float
        ``EK3_WIND_P_NSE`` (0.2 m/s^2): wind process noise, ``(dt * EK3_WIND_P_NSE)^2`` per EKF step
        of ``ekf_dt`` (``EKF_TARGET_DT``, 12 ms); the height-rate scaling (``EK3_WIND_PSCALE``) is
        left out.
    unhealthy_after_s : float
        A sensor with no sample for this long is unhealthy (not used) until data resume.
    min_ground_speed : float
        The EKF fuses airspeed in flight only: here, not landed and the GPS ground speed above
        this (5 m/s).
    """

    wind_gate: float = 5.0
    wind_max: float = 0.0
    options: int = OPTION_DISABLE | OPTION_REENABLE | OPTION_EKF_CONSISTENCY
    primary: int = 0
    max_sensors: int = 2
    check_period_s: float = 0.2
    decay: float = 0.90
    grow: float = 0.98
    disable_below: float = 0.1
    reenable_above: float = 0.95
    eas_noise: float = 1.4
    eas_gate: float = 4.0
    wind_p_nse: float = 0.2
    ekf_dt: float = 0.012
    unhealthy_after_s: float = 1.0
    min_ground_speed: float = 5.0


class _Wind:
    """A horizontal wind estimate ``[w_N, w_E]`` from true airspeed and ground velocity (the
    airspeed fusion of PX4's ``WindEstimator`` and of EKF3's wind states): the predicted airspeed is
    ``|v - w|`` (``v`` NED, the vertical air velocity taken as the vertical ground velocity)."""

    #: Initial wind variance (m^2/s^2): the estimators' covariance limit, 5 m/s.
    P0 = 25.0

    def __init__(self, r_var: float, gate: float) -> None:
        self.r_var = r_var
        self.gate = gate
        self.w = np.zeros(2)
        self.P = np.zeros((2, 2))
        self.ready = False
        self.t_start = math.nan

    def start(self, t: float, v: np.ndarray, tas: float) -> bool:
        """Wind from the ground track (zero sideslip, no crab); not below 3 m/s ground speed."""
        ground = math.hypot(v[0], v[1])
        if ground < 3.0 or not math.isfinite(tas):
            return False
        horizontal = math.sqrt(max(tas * tas - v[2] * v[2], 0.0))
        self.w[:] = (v[0] - horizontal * v[0] / ground, v[1] - horizontal * v[1] / ground)
        self.P[:] = ((self.P0, 0.0), (0.0, self.P0))
        self.ready = True
        self.t_start = t
        return True

    def grow(self, variance: float) -> None:
        self.P[0, 0] += variance
        self.P[1, 1] += variance

    def innovation(self, v: np.ndarray, tas: float) -> tuple[float, float, np.ndarray]:
        """``(tas - predicted, innovation variance, H)``."""
        a_n, a_e = v[0] - self.w[0], v[1] - self.w[1]
        predicted = math.sqrt(a_n * a_n + a_e * a_e + v[2] * v[2])
        h = np.array((-a_n, -a_e)) / max(predicted, 1e-3)
        return tas - predicted, float(h @ self.P @ h) + self.r_var, h

    def fuse(self, v: np.ndarray, tas: float) -> bool:
        """Fuse one TAS unless its innovation is beyond the gate; True when fused."""
        innov, s, h = self.innovation(v, tas)
        if innov * innov > self.gate * self.gate * s:
            return False
        k = self.P @ h / s
        self.w += k * innov
        self.P -= np.outer(k, h @ self.P)
        self.P = 0.5 * (self.P + self.P.T)
        for i in range(2):
            self.P[i, i] = min(self.P[i, i], self.P0)
        return True


def _hold(values: np.ndarray, before: np.ndarray) -> np.ndarray:
    """Each column's latest finite value at or before each row (``before`` ahead of the first)."""
    rows = np.vstack([before[None, :], values])
    idx = np.where(np.isfinite(rows), np.arange(len(rows))[:, None], 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    return np.take_along_axis(rows, idx, axis=0)[1:]


def _nanmedian(values: np.ndarray) -> np.ndarray:
    """Row medians ignoring NaN (every row has a finite value)."""
    return np.nanmedian(values, axis=1) if values.size else np.empty(0)


class _Base:
    """What both baselines share: the output contract, vane pass-through, counts."""

    name = ""

    def __init__(self, layout: ProbeLayout) -> None:
        self.layout = layout
        self._var = layout.variable_index
        self._tas_cols = [int(j) for j in np.flatnonzero(self._var == 0)]
        self._counts = np.zeros(len(COUNT_NAMES), dtype=np.int64)
        self._last = np.full(layout.n_probes, np.nan)  # latest finite reading
        self._last_t = np.full(layout.n_probes, np.nan)
        self._last_att = np.full(2, np.nan)
        self._t_prev = math.nan

    @property
    def counts(self) -> dict[str, int]:
        return {name: int(c) for name, c in zip(COUNT_NAMES, self._counts)}

    def _take(self, batch: StepBatch, k: int) -> None:
        """Note the step's fresh airspeed readings."""
        t = float(batch.t[k])
        for j in self._tas_cols:
            if batch.probes_fresh[k, j] and math.isfinite(batch.probes[k, j]):
                self._last[j] = batch.probes[k, j]
                self._last_t[j] = t

    def _fresh(self, batch: StepBatch, k: int, j: int) -> bool:
        return bool(batch.probes_fresh[k, j]) and math.isfinite(batch.probes[k, j])

    def _vanes_and_counts(self, batch: StepBatch, out: StepOutputs) -> None:
        """alpha, beta: the median of the fresh probes (never judged), and of the latest readings as
        the state; attitude held; samples counted."""
        fresh = batch.probes_fresh
        finite = fresh & np.isfinite(batch.probes)
        self._counts[_AIR_USED] += int(finite.sum())
        self._counts[_REJECTED_AIR] += int((fresh & ~finite).sum())
        z = np.where(finite, batch.probes, np.nan)
        held = _hold(z, self._last)
        self._last[:] = held[-1]
        att_ok = batch.attitude_fresh & np.isfinite(batch.attitude).all(axis=1)
        self._counts[_ATTITUDE_USED] += int(att_ok.sum())
        self._counts[_REJECTED_ATTITUDE] += int((batch.attitude_fresh & ~att_ok).sum())
        att = _hold(np.where(att_ok[:, None], batch.attitude, np.nan), self._last_att)
        self._last_att[:] = att[-1]
        out.state[:, 3:5] = att
        for v in (1, 2):
            cols = np.flatnonzero(self._var == v)
            if not len(cols):
                continue
            n = finite[:, cols].sum(axis=1)
            some = n > 0
            out.fused[some, v] = _nanmedian(z[some][:, cols])
            out.weight[:, cols] = np.where(finite[:, cols], 1.0 / np.maximum(n, 1)[:, None], 0.0)
            known = np.isfinite(held[:, cols]).any(axis=1)
            out.state[known, v] = _nanmedian(held[known][:, cols])

    def _airspeed_output(self, batch: StepBatch, k: int, out: StepOutputs, selected: int | None) -> None:
        """The selected sensor's reading; with none usable, the median of all, flagged."""
        if selected is not None:
            if self._fresh(batch, k, selected):
                out.fused[k, 0] = batch.probes[k, selected]
                out.weight[k, selected] = 1.0
            out.state[k, 0] = self._last[selected]
            return
        cols = [j for j in self._tas_cols if self._fresh(batch, k, j)]
        if cols:
            out.fused[k, 0] = float(np.median(batch.probes[k, cols]))
            out.weight[k, cols] = 1.0 / len(cols)
            out.median[k, 0] = True
        held = [self._last[j] for j in self._tas_cols if math.isfinite(self._last[j])]
        if held:
            out.state[k, 0] = float(np.median(held))

    @staticmethod
    def _velocity(batch: StepBatch, k: int) -> np.ndarray | None:
        if batch.velocity is None:
            return None
        v = batch.velocity[k]
        return v if np.isfinite(v).all() else None

    def _event(self, out: StepOutputs, t: float, kind: str, column: int, detail: str) -> None:
        out.events.append(Event(t, kind, "tas", int(self.layout.probe_number[column]), detail=detail))


class Px4AirspeedValidator(_Base):
    """PX4's airspeed selector: each airspeed sensor has its own validator and wind estimator.

    Per sensor (``AirspeedValidator``), with ``ASPD_DO_CHECKS`` = 7 by default:

    - data missing: no sample for more than 1 s invalidates the sensor at once;
    - data stuck: a reading exactly constant (to float epsilon) for ``DATA_STUCK_TIMEOUT`` (2 s)
      in fixed-wing flight invalidates it at once;
    - innovation: ``|TAS - |v_ground - wind||``, with the sensor's own wind estimate (fused from
      its own TAS, ``ASPD_TAS_NOISE``, gated at ``ASPD_TAS_GATE``), above ``ASPD_FS_INNOV`` is
      integrated over time (reset to zero once below); the check fails once the integral exceeds
      ``ASPD_FS_INTEG``, and a check failing for ``ASPD_FS_T_STOP`` invalidates the sensor. The check
      waits 5 s after the wind estimator starts and is held (integral reset) while the ground
      velocity is missing;
    - load factor (bit 3, off by default): the filtered ``|A_z| / g`` over the lift ratio
      ``(TAS / FW_AIRSPD_STALL)^2`` above 1.1 (PX4 uses the calibrated airspeed; a batch has the
      true airspeed, which reads higher at altitude: a less sensitive check).

    The selector uses ``ASPD_PRIMARY`` while it is valid, else the first valid sensor; with none,
    ``ASPD_FALLBACK`` = 0 disables airspeed (here: the median, flagged). ``ASPD_FS_T_START`` = -1: an
    invalid sensor is not used again in flight. Checks run in fixed-wing flight only: not landed
    (where the batch says) and, since landing, a sensor has read more than ``FW_AIRSPD_STALL``.

    PX4 fuses ``vehicle_local_position`` velocity (its EKF's); a batch has the GPS ground velocity,
    used as it is. The airspeed scale estimate (``ASPD_SCALE_APPLY``) is left out (scale 1).
    """

    name = "px4-airspeed-validator"

    def __init__(self, layout: ProbeLayout, config: Px4Config | None = None) -> None:
        super().__init__(layout)
        self.config = c = config or Px4Config()
        n = len(self._tas_cols)
        self.valid = [True] * n
        self._winds = [_Wind(c.tas_noise**2, c.tas_gate) for _ in range(n)]
        self._t_predict = [math.nan] * n
        self._t_fused = [-math.inf] * n
        self._integ = [0.0] * n
        self._innov_failed = [False] * n
        self._t_check = [math.nan] * n
        self._stuck_value = [math.nan] * n
        self._t_unequal = [math.nan] * n
        self._load_ratio = [0.5] * n
        self._t_passed = [math.nan] * n
        self._t_failed = [math.nan] * n
        self._takeoff = True
        self._selected = min(max(c.primary, 1), n) - 1 if n else None

    def _checks(self, i: int, j: int, t: float, z: float, v, flying: bool, accel_z: float) -> str | None:
        """One sample of sensor ``i`` (column ``j``): update its checks; the failing one's name."""
        c = self.config
        wind = self._winds[i]
        # The wind estimator (its covariance grows once a second; it fuses at most at 10 Hz).
        if wind.ready:
            if math.isnan(self._t_predict[i]):
                self._t_predict[i] = t
            elif t - self._t_predict[i] >= 1.0:
                wind.grow(c.wind_nsd**2 * (t - self._t_predict[i]))
                self._t_predict[i] = t
        if v is not None and flying:
            if not wind.ready:
                wind.start(t, v, z)
            elif t - self._t_fused[i] >= c.fuse_period_s:
                wind.fuse(v, z)
                self._t_fused[i] = t
        failed = None
        if c.do_checks & CHECK_STUCK:
            if abs(z - self._stuck_value[i]) > np.finfo(np.float32).eps or math.isnan(self._t_unequal[i]):
                self._t_unequal[i] = t
                self._stuck_value[i] = z
            if flying and t - self._t_unequal[i] > c.data_stuck_s:
                failed = "data_stuck"
        if c.do_checks & CHECK_INNOVATION:
            if not flying or not wind.ready or t - wind.t_start < c.wind_settle_s:
                self._innov_failed[i] = False
                self._integ[i] = 0.0
            elif v is None:
                self._integ[i] = 0.0  # nav velocity not good: the check waits, its verdict stays
            else:
                dt = min(max(t - self._t_check[i], 0.01), 0.2) if math.isfinite(self._t_check[i]) else 0.01
                a_n, a_e = v[0] - wind.w[0], v[1] - wind.w[1]
                innov = abs(z - math.sqrt(a_n * a_n + a_e * a_e + v[2] * v[2]))
                if innov > c.fs_innov:
                    self._integ[i] += dt * (innov - c.fs_innov)
                else:
                    self._integ[i] = 0.0
                self._innov_failed[i] = self._integ[i] > c.fs_integ
            self._t_check[i] = t
            if self._innov_failed[i] and failed is None:
                failed = "innovation"
        load_failed = False
        if c.do_checks & CHECK_LOAD_FACTOR:
            if flying:
                lift = (max(z, 0.7) / max(c.airspeed_stall, 1.0)) ** 2
                ratio = 0.95 * self._load_ratio[i] + 0.05 * (abs(accel_z) / 9.81) / lift
                self._load_ratio[i] = min(max(ratio, 0.25), 2.0)
                load_failed = self._load_ratio[i] > 1.1
            else:
                self._load_ratio[i] = 0.5
            if load_failed and failed is None:
                failed = "load_factor"
        # Status (update_airspeed_valid_status).
        if failed is not None:
            self._t_failed[i] = t
        else:
            self._t_passed[i] = t
        if math.isnan(self._t_passed[i]):
            self._t_passed[i] = t
        if self.valid[i]:
            both = self._innov_failed[i] and load_failed
            if both or failed == "data_stuck" or (failed is not None and t - self._t_passed[i] > c.fs_t_stop):
                return failed
        return None

    def run(self, batch: StepBatch) -> StepOutputs:
        c = self.config
        out = empty_outputs(batch.t, self.layout.n_probes)
        tas = self._tas_cols
        for k in range(len(batch)):
            t = float(batch.t[k])
            self._take(batch, k)
            v = self._velocity(batch, k)
            landed = batch.landed is not None and bool(batch.landed[k])
            if landed:
                self._takeoff = True
            elif any(self._fresh(batch, k, j) and batch.probes[k, j] > c.airspeed_stall for j in tas):
                self._takeoff = False
            flying = not landed and not self._takeoff
            for i, j in enumerate(self._tas_cols):
                if c.do_checks and self.valid[i] and math.isfinite(self._last_t[j]):
                    if t - self._last_t[j] > c.data_missing_s:
                        self.valid[i] = False
                        self._t_failed[i] = t
                        self._event(out, t, "isolated", j, "data_missing")
                        continue
                if not self._fresh(batch, k, j):
                    continue
                if v is None:
                    self._counts[_NO_GROUND_VELOCITY] += 1
                if not c.do_checks:
                    continue
                failed = self._checks(i, j, t, float(batch.probes[k, j]), v, flying, float(batch.imu[k, 2]))
                if failed is not None:
                    self.valid[i] = False
                    self._event(out, t, "isolated", j, failed)
                elif (
                    not self.valid[i]
                    and c.fs_t_start > 0
                    and t - self._t_failed[i] > c.fs_t_start
                    and t - self._last_t[j] <= c.data_missing_s
                ):
                    self.valid[i] = True
                    self._event(out, t, "readmitted", j, "")
            # Selection: the current sensor while valid, else the first valid one.
            if self._selected is None or not self.valid[self._selected]:
                self._selected = next((i for i, ok in enumerate(self.valid) if ok), None)
            chosen = None if self._selected is None else self._tas_cols[self._selected]
            self._airspeed_output(batch, k, out, chosen)
            for i, j in enumerate(self._tas_cols):
                out.isolated[k, j] = not self.valid[i]
        self._vanes_and_counts(batch, out)
        return out


class ArduPilotAirspeedHealth(_Base):
    """ArduPilot's airspeed health checks (``AP_Airspeed::check_sensor_ahrs_wind_max_failures``).

    Every 200 ms, for each of at most ``AIRSPEED_MAX_SENSORS`` (2) sensors: its EKF airspeed
    innovation test ratio ``|innovation| / sqrt(innovation variance)`` against ``ARSPD_WIND_GATE`` (5;
    x0.7 while the sensor is disabled), with ``ARSPD_OPTIONS`` bit 3; and, if ``ARSPD_WIND_MAX`` > 0,
    |airspeed - GPS ground speed| against it. A bad check multiplies ``health_probability`` by 0.9,
    a good one moves it 2 % towards 1. Below 0.1 the sensor is disabled (bit 0, ``ARSPD_USE`` set to
    0), above 0.95 a disabled sensor is re-enabled (bit 1). Without a GPS fix a disabled sensor is
    re-enabled as the fall-back. A sensor with no data for 1 s is unhealthy and not used until data
    resume.

    The EKF here is a wind estimate fused from the sensor in use (``EK3_EAS_M_NSE``, gated at
    ``EK3_EAS_I_GATE``), not EKF3's 24 states: the innovation of each sensor is against that wind
    and the GPS ground velocity (EKF3 reports the innovation of the airspeed it fuses; its shadow
    fusion keeps reporting it for a disabled sensor). The EKF fuses in flight only (not landed,
    ground speed above 5 m/s). The sensor used is ``ARSPD_PRIMARY`` when in use and healthy, else
    the first one that is; a third probe is never connected, judged or used.
    """

    name = "ardupilot-airspeed-health"

    def __init__(self, layout: ProbeLayout, config: ArduPilotConfig | None = None) -> None:
        super().__init__(layout)
        self.config = c = config or ArduPilotConfig()
        self._sensors = self._tas_cols[: c.max_sensors]
        n = len(self._sensors)
        self.use = [True] * n
        self.healthy = [True] * n
        self._backup = [False] * n
        self.health_probability = [1.0] * n
        self.test_ratio = [0.0] * n
        self._t_check = -math.inf
        self._wind = _Wind(c.eas_noise**2, c.eas_gate)
        self._t_ekf = math.nan
        self._primary = min(c.primary, n - 1) if n else None

    def _usable(self, i: int) -> bool:
        return self.use[i] and self.healthy[i]

    def _select(self) -> int | None:
        n = len(self._sensors)
        if not n:
            return None
        user = min(self.config.primary, n - 1)
        if self._usable(user):
            return user
        if self._primary is not None and self._usable(self._primary):
            return self._primary
        return next((i for i in range(n) if self._usable(i)), None)

    def _health_check(self, out: StepOutputs, t: float, v) -> None:
        c = self.config
        for i, j in enumerate(self._sensors):
            z = self._last[j]
            if not math.isfinite(z) or z <= 0:
                continue
            if v is None:
                if not self.use[i] and self._backup[i]:
                    self.use[i], self._backup[i] = True, False
                    self._event(out, t, "readmitted", j, "gps_fallback")
                continue
            ratio = 0.0
            if self._wind.ready and math.isfinite(self._t_ekf) and t - self._t_ekf < 1.0:
                innov, s, _ = self._wind.innovation(v, z)
                ratio = abs(innov) / math.sqrt(s)
            self.test_ratio[i] = ratio
            inconsistent = False
            if c.wind_gate > 0 and c.options & OPTION_EKF_CONSISTENCY:
                gate = c.wind_gate * (1.0 if self.use[i] else 0.7)
                inconsistent = ratio > gate
            implausible = c.wind_max > 0 and abs(z - math.hypot(v[0], v[1])) > c.wind_max
            p = self.health_probability[i]
            p = c.decay * p if inconsistent or implausible else c.grow * p + (1.0 - c.grow)
            self.health_probability[i] = p
            if self.use[i]:
                if c.options & OPTION_DISABLE and p < c.disable_below:
                    self.use[i], self._backup[i] = False, True
                    self._event(out, t, "isolated", j, "ekf_consistency" if inconsistent else "wind_max")
            elif c.options & OPTION_REENABLE and self._backup[i] and p > c.reenable_above:
                self.use[i], self._backup[i] = True, False
                self._event(out, t, "readmitted", j, "")

    def run(self, batch: StepBatch) -> StepOutputs:
        c = self.config
        out = empty_outputs(batch.t, self.layout.n_probes)
        q_rate = c.ekf_dt * c.wind_p_nse**2  # (dt * EK3_WIND_P_NSE)^2 per EKF step of dt
        for k in range(len(batch)):
            t = float(batch.t[k])
            self._take(batch, k)
            v = self._velocity(batch, k)
            for i, j in enumerate(self._sensors):
                fresh = self._fresh(batch, k, j)
                if fresh and v is None:
                    self._counts[_NO_GROUND_VELOCITY] += 1
                stale = not math.isfinite(self._last_t[j]) or t - self._last_t[j] > c.unhealthy_after_s
                if self.healthy[i] and stale and math.isfinite(self._last_t[j]):
                    self.healthy[i] = False
                    if self.use[i]:
                        self._event(out, t, "isolated", j, "unhealthy")
                elif not self.healthy[i] and fresh:
                    self.healthy[i] = True
                    if self.use[i]:
                        self._event(out, t, "readmitted", j, "")
            self._primary = self._select()
            # The EKF's wind: propagated every step, fused from the sensor in use, in flight.
            landed = batch.landed is not None and bool(batch.landed[k])
            if self._wind.ready and math.isfinite(self._t_prev):
                self._wind.grow(q_rate * max(t - self._t_prev, 0.0))
            self._t_prev = t
            if self._primary is not None and v is not None and not landed:
                j = self._sensors[self._primary]
                if self._fresh(batch, k, j) and math.hypot(v[0], v[1]) > c.min_ground_speed:
                    z = float(batch.probes[k, j])
                    if not self._wind.ready:
                        self._wind.start(t, v, z)
                    else:
                        self._wind.fuse(v, z)
                    self._t_ekf = t
            if t - self._t_check >= c.check_period_s - 1e-6:
                self._t_check = t
                self._health_check(out, t, v)
                self._primary = self._select()
            chosen = None if self._primary is None else self._sensors[self._primary]
            self._airspeed_output(batch, k, out, chosen)
            for i, j in enumerate(self._sensors):
                out.isolated[k, j] = not self._usable(i)
        self._vanes_and_counts(batch, out)
        return out
