"""The pitot-only model: GPS ground velocity and a wind estimate predict what each pitot should read.

Most drones carry a pitot and no vanes, so the paper's five-state model has no alpha or beta to
observe. DESIGN.md's answer for them is this model, built on the same monitor: the state is the
horizontal wind ``w = [w_N, w_E]`` (m/s, a random walk of intensity ``wind_sigma_m_s`` per sqrt(s));
the GPS ground velocity ``v = [v_N, v_E, v_D]`` (NED, m/s) is an input; each pitot should read the
true airspeed ``h(w; v) = sqrt((v_N - w_N)^2 + (v_E - w_E)^2 + v_D^2)`` (still vertical air). The
innovation of every probe is taken against that prediction, with the theoretical variance
``H P H' + R_probe + R_v`` (``R_v``: the ground velocity's own error, GPS noise and the hold between
its samples); then the paper's windowed MSE, threshold, isolation with hysteresis and hold time,
silence, and MSE-reciprocal fusion (eqs. 27-30), and a Joseph-form update with the fused reading.

What it can and cannot see: a probe that departs from the others (bias, noise, oscillation,
runaway, stuck, dropout) is isolated as in the five-state model; a common-mode error of every
pitot is taken for wind while the aircraft flies straight, and shows only when a turn changes the
heading (a wind does not turn with the aircraft; a pitot error does). Two pitots of three drifting
together pull the wind along, and the healthy third is the one off it: the monitor's held readings
settle that dispute with the wind held (this model's corrections summed and taken off), while the
airflow keeps its direction (:func:`_held_turned`), from a wind started on the heading where the
source gives one (:func:`_start_wind`). Below a ground speed of
``min_airspeed_m_s`` (on the ground, hovering, or into a headwind as strong as the airspeed)
nothing is monitored.

The math is in plain functions (:func:`airspeed`, :func:`airspeed_jacobian`) beside the compiled
loop :func:`run_wind_steps`, which mirrors :func:`adsmon.core.kernel.run_steps`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernel
from .borrow import borrowed, keep_alive
from .config import EngineConfig
from .engine import MonitoredModel, kernel_outputs, landed_steps, probe_parameters, run_in_chunks
from .monitor import (
    C_AIR_NO_VELOCITY,
    C_AIR_USED,
    C_GAPS,
    C_NOT_MONITORED,
    C_UNINITIALISED,
    CM_BUCKETS,
    CM_WIND_LONG_BUCKETS,
    D_GROUND_SLOW,
    D_LANDED,
    EV_DATA_GAP,
    HELD_BUCKETS,
    HV_DISPUTE,
    HV_SINCE,
    HV_TURNED,
    common_mode,
    event,
    monitor_variables,
    note_corrections,
    note_rejected,
    restart_calibration,
    restart_windows,
    settled,
    take_air_and_attitude,
    update_phase,
)
from .types import ProbeLayout, StepBatch, StepOutputs

MODEL_NAME = "wind (GPS ground velocity and a wind estimate predict the pitots)"


#: The pitot-only model's common-mode limit, as a multiple of ``tas.common_mode_limit``.
WIND_COMMON_MODE_FACTOR = 1.5


@njit(cache=True, error_model="numpy")
def airspeed(wind, velocity):
    """True airspeed predicted from the wind ``[w_N, w_E]`` and ground velocity ``[v_N, v_E, v_D]``, m/s."""
    a_n = velocity[0] - wind[0]
    a_e = velocity[1] - wind[1]
    return math.sqrt(a_n * a_n + a_e * a_e + velocity[2] * velocity[2])


@njit(cache=True, error_model="numpy")
def airspeed_jacobian(wind, velocity, out):
    """``d airspeed / d wind`` into ``out`` (shape (2,)); returns the airspeed."""
    h = airspeed(wind, velocity)
    if h < 1e-9:  # no air-relative motion: no direction to speak of
        out[0] = 0.0
        out[1] = 0.0
        return h
    out[0] = -(velocity[0] - wind[0]) / h
    out[1] = -(velocity[1] - wind[1]) / h
    return h


@njit(cache=True, error_model="numpy")
def _update(x, P, H, innovation, r, K):
    """Scalar update, Joseph form, 2 states."""
    ph0 = P[0, 0] * H[0] + P[0, 1] * H[1]
    ph1 = P[1, 0] * H[0] + P[1, 1] * H[1]
    s = H[0] * ph0 + H[1] * ph1 + r
    K[0] = ph0 / s
    K[1] = ph1 / s
    x[0] += K[0] * innovation
    x[1] += K[1] * innovation
    a00, a01 = 1.0 - K[0] * H[0], -K[0] * H[1]
    a10, a11 = -K[1] * H[0], 1.0 - K[1] * H[1]
    # P <- A P A' + r K K'
    b00 = a00 * P[0, 0] + a01 * P[1, 0]
    b01 = a00 * P[0, 1] + a01 * P[1, 1]
    b10 = a10 * P[0, 0] + a11 * P[1, 0]
    b11 = a10 * P[0, 1] + a11 * P[1, 1]
    p00 = b00 * a00 + b01 * a01 + r * K[0] * K[0]
    p01 = b00 * a10 + b01 * a11 + r * K[0] * K[1]
    p11 = b10 * a10 + b11 * a11 + r * K[1] * K[1]
    P[0, 0], P[0, 1], P[1, 0], P[1, 1] = p00, p01, p01, p11


@njit(cache=True, error_model="numpy")
def _start_wind(x, P, v, mean, p0_wind, heading):
    """The wind that explains the mean reading ``mean`` (m/s): the ground velocity ``v`` less the
    horizontal airspeed along ``heading`` (rad; no sideslip); without a heading (NaN), along the
    track, the cross component not observed yet (it barely changes the airspeed)."""
    v_h = math.hypot(v[0], v[1])
    z_h = math.sqrt(max(mean * mean - v[2] * v[2], 0.0))
    P[0, 0], P[0, 1], P[1, 0], P[1, 1] = p0_wind, 0.0, 0.0, p0_wind
    if math.isfinite(heading):
        x[0] = v[0] - z_h * math.cos(heading)
        x[1] = v[1] - z_h * math.sin(heading)
        return
    scale = 1.0 - z_h / v_h if v_h > 1e-3 else 0.0
    x[0] = v[0] * scale
    x[1] = v[1] * scale


#: The held prediction (the wind held, see the monitor's ``HELD_BUCKETS``) settles no dispute once
#: the airspeed's sensitivity to the wind, ``H``, has moved by more than this since the dispute's
#: reference (``2 sin(turn / 2)`` in a turn, 0.3: 17 deg; ``1 - cos`` of a climb's angle, which
#: it takes 46 deg to reach): a wind error then moves the
#: prediction by ``(H - H_ref) . dw``, and the summed corrections stand for the held wind less
#: well. (ALFA 2018-07-30-17-36-35, a 40 deg turn at 17 m/s, isolated two healthy pitots of three
#: at 0.5; of 50 simulated two-pitot drifts, with a variant that also shaped the wind's covariance
#: by the heading, 40 were right at 0.1 and 0.2, 43 at 0.35 and 0.5; 42 at 0.3 as kept.)
HELD_TURN_MAX = 0.3
#: A held verdict counts once the same one has held this long (s): a pitot's smoothed held
#: reading on its way past the others reads "held its course" for a tenth of a second, and the
#: held wind lacks a gust front's change, so the healthy ones look as if they had moved (a 3 % bias
#: 5 s after a front: the biased pitot alone was fused for 0.1 s). Not on the five-state model,
#: whose verdict must come before the MSE isolates the healthy third (its drift pairs 174 -> 136
#: of 200 with 1 s).
WIND_HELD_CONFIRM_S = 1.0
#: Seconds of ``H`` kept (one sample a second): for the held reference HELD_BUCKETS seconds back,
#: and for the common-mode windows, the long one's too (:func:`_windows_turned`).
H_RING = CM_WIND_LONG_BUCKETS + 1
#: The common-mode test counts a window in which ``H`` moved by more than this (29 deg of turn)
#: as one whose sums spread more (``CM_WIND_TURN_SUM_BUCKETS``). Not judging such windows at all
#: kept the alarms away too, but missed the runaways of every pitot found in turns of 35-100 deg
#: (moderate turbulence 49 -> 40 of 50 flights, light 50 -> 42).
WIND_CM_TURN_MAX = 0.5


@njit(cache=True, error_model="numpy")
def _moved(H, kept_0, kept_1, limit):
    """Whether ``H`` (shape (2,)) is more than ``limit`` from a kept value (``kept_0``,
    ``kept_1``; scalars, not a view of the ring's row: the common-mode flags ask every step)."""
    d0 = H[0] - kept_0
    d1 = H[1] - kept_1
    return d0 * d0 + d1 * d1 > limit * limit


@njit(cache=True, error_model="numpy")
def _held_turned(tk, H, h_ring, mon):
    """Flag in the monitor whether the airflow turned since the reference of a dispute of the pitots
    (the one under way, or one that would begin now): ``H`` (d airspeed / d wind, shape (2,)) against
    its value ``HELD_BUCKETS`` s before the dispute began, kept once a second in ``h_ring``
    (``H_RING + 1``, 3: H and the second, then the dispute's reference and its start)."""
    second = math.floor(tk)
    i = int(second) % H_RING
    if h_ring[i, 2] != second:
        h_ring[i, 0] = H[0]
        h_ring[i, 1] = H[1]
        h_ring[i, 2] = second
    held_v = mon[37]
    ongoing = held_v[0, HV_DISPUTE] == 1.0
    start = held_v[0, HV_SINCE] if ongoing else tk
    ref = h_ring[H_RING]
    if not (ongoing and ref[2] == start):
        back = math.floor(start) - HELD_BUCKETS
        j = int(back) % H_RING
        if h_ring[j, 2] != back:
            held_v[0, HV_TURNED] = 1.0  # no reference kept: nothing to say the air held its course
            return
        ref[0] = h_ring[j, 0]
        ref[1] = h_ring[j, 1]
        ref[2] = start if ongoing else np.nan
    held_v[0, HV_TURNED] = 1.0 if _moved(H, ref[0], ref[1], HELD_TURN_MAX) else 0.0


@njit(cache=True, error_model="numpy")
def _windows_turned(tk, H, h_ring):
    """Whether ``H`` (shape (2,)) moved by more than ``WIND_CM_TURN_MAX`` from any of its values
    kept in ``h_ring`` (:func:`_held_turned` keeps one a second) over the common-mode window's last
    ``CM_BUCKETS`` s, and over the long window's ``CM_WIND_LONG_BUCKETS`` s: two flags, in one
    pass. Each is also raised where a second of its window is not kept (after a data gap, which
    clears the ring but not the common-mode window): a turn there is not known not to have
    happened."""
    now = math.floor(tk)
    kept, kept_long = 0, 0
    turned, turned_long = False, False
    for j in range(H_RING):
        second = h_ring[j, 2]
        if not now - CM_WIND_LONG_BUCKETS <= second <= now:
            continue
        kept_long += 1
        recent = second >= now - CM_BUCKETS
        if recent:
            kept += 1
        if turned or (turned_long and not recent):
            continue
        if _moved(H, h_ring[j, 0], h_ring[j, 1], WIND_CM_TURN_MAX):
            turned_long = True
            turned = recent
    return turned or kept < CM_BUCKETS + 1, turned_long or kept_long < CM_WIND_LONG_BUCKETS + 1


@njit(cache=True, error_model="numpy")
def _restart_windows(mon, prm, tk, h_ring):
    """The monitor's windows and held readings start again at ``tk`` (s), and so does the history
    of ``H`` behind their reference (``h_ring``, :func:`_held_turned`; the common-mode window,
    which goes on, then counts as turned: :func:`_windows_turned`)."""
    h_ring[:, 2] = np.nan
    restart_windows(mon, prm, tk)


@njit(cache=True, error_model="numpy", nogil=True)
def run_wind_steps(
    mode,
    t,
    att,
    att_fresh,
    heading,
    z,
    z_fresh,
    vel,
    landed,
    prm,
    fprm,
    x,
    P,
    scal,
    phase,
    h_ring,
    mon,
    counts,
    outs,
    evb,
):
    """Run the pitot-only FDI over ``len(t)`` steps; state arrays are updated in place.

    ``fprm = [q_wind, r_vel, p0_wind, min_airspeed, gap_s, phase_hold_s, settle_s]``; ``scal`` holds
    ``[t_prev, initialised, t_last_reject_event, heading, t_heading]`` (the latest heading read, rad,
    and when), ``phase`` the monitored phase, ``h_ring`` the airspeed's wind sensitivity kept for
    :func:`_held_turned` and :func:`_windows_turned` (``H_RING + 1``, 3); ``heading`` (rad, NaN:
    none) is read where ``att_fresh``; every probe is an airspeed probe. ``outs`` as the
    five-state kernel's. Returns the number of steps done (fewer when the event buffers are nearly
    full).
    """
    # Borrowed views (no reference counting, see :mod:`adsmon.core.borrow`): the caller owns these.
    t, att, att_fresh, heading, z, z_fresh, vel, landed = borrowed(
        (t, att, att_fresh, heading, z, z_fresh, vel, landed)
    )
    h_ring = borrowed(h_ring)
    prm, fprm, x, P, scal, phase, mon, counts, outs, evb = borrowed(
        (prm, fprm, x, P, scal, phase, mon, counts, outs, evb)
    )
    q_wind, r_vel, p0_wind, min_airspeed = fprm[0], fprm[1], fprm[2], fprm[3]
    gap_s, phase_hold_s, settle_s = fprm[4], fprm[5], fprm[6]
    o_state, o_bias, o_fused, o_innov, o_mse, o_thr, o_weight, o_noise, o_median, o_isolated, o_q = outs
    isolated, last_z, last_fresh, last_att, q_gain = mon[5], mon[7], mon[8], mon[23], mon[21]
    n = t.shape[0]
    n_probes = z.shape[1]
    cap = evb[0].shape[0]
    per_step_events = 2 * n_probes + 8
    owned = (
        np.zeros(n_probes, dtype=np.int64),  # every probe an airspeed probe
        np.zeros(3, dtype=np.int64),
        np.zeros(n_probes, dtype=np.bool_),
        np.zeros(max(n_probes * n_probes, 4)),
        np.zeros(2),
        np.zeros(2),
        np.zeros(3),
        np.zeros(3),
        np.zeros(3),
        np.zeros(3),
        np.zeros((6, 3)),
        np.full((2, 3), np.nan),  # no witness of the wind model's airspeed
    )
    var_of_probe, n_per_var, valid, scratch, H, K, v, pred, pvar, corr, res, no_witness = borrowed(owned)
    n_per_var[0] = n_probes
    mon_outs = (o_fused, o_innov, o_mse, o_thr, o_weight, o_noise, o_median)
    adaptive = mode == kernel.MODE_ADAPTIVE
    for k in range(n):
        if evb[7][0] + per_step_events > cap:
            keep_alive(owned)
            return k
        tk = t[k]
        n_valid, _, rejected = take_air_and_attitude(
            k, tk, z, z_fresh, att, att_fresh, valid, last_fresh, last_att, last_z, counts
        )
        if rejected:
            note_rejected(tk, scal, evb)
        if att_fresh[k] and math.isfinite(heading[k]):
            scal[3] = heading[k]
            scal[4] = tk
        # A heading older than a data gap says little of where the nose points now.
        heading_now = scal[3] if 0.0 <= tk - scal[4] <= gap_s else np.nan
        vel_ok = math.isfinite(vel[k, 0]) and math.isfinite(vel[k, 1]) and math.isfinite(vel[k, 2])
        for i in range(3):
            v[i] = vel[k, i]
        o_state[k, 1] = np.nan
        o_state[k, 2] = np.nan
        o_state[k, 3] = last_att[0]
        o_state[k, 4] = last_att[1]
        for i in range(3):
            o_q[k, i] = q_gain[i]
        for j in range(n_probes):
            o_isolated[k, j] = isolated[j]
        if not vel_ok:
            counts[C_AIR_NO_VELOCITY] += n_valid

        # Moving over the ground, not the predicted airspeed: a stuck-at-zero pitot on a flying
        # aircraft must not switch its own monitoring off by making that prediction small, and on
        # the ground or hovering a pitot reads gusts that no wind model follows.
        ok = vel_ok and not landed[k] and math.hypot(v[0], v[1]) >= min_airspeed
        change = update_phase(tk, ok, D_LANDED if landed[k] else D_GROUND_SLOW, phase, phase_hold_s, evb)
        if phase[0] != 1.0 or not vel_ok:
            if vel_ok:  # without a ground velocity the samples are counted as such above
                counts[C_NOT_MONITORED] += n_valid
            scal[0] = tk
            o_state[k, 0] = airspeed(x, v) if vel_ok and scal[1] == 1.0 else np.nan
            continue
        if change == 1 or scal[1] == 0.0:
            mean = kernel.consolidated(0, last_z, var_of_probe, isolated, scratch)
            if not math.isfinite(mean):
                counts[C_UNINITIALISED] += 1
                counts[C_NOT_MONITORED] += n_valid
                continue
            counts[C_AIR_USED] += n_valid
            _start_wind(x, P, v, mean, p0_wind, heading_now)
            _restart_windows(mon, prm, tk, h_ring)
            restart_calibration(mon)
            scal[1] = 1.0
            scal[0] = tk
            o_state[k, 0] = airspeed(x, v)
            continue
        counts[C_AIR_USED] += n_valid

        dt = tk - scal[0]
        if not (dt > 0.0) or dt > gap_s:
            counts[C_GAPS] += 1
            event(evb, tk, EV_DATA_GAP, -1, 0, np.nan, np.nan, 0)
            _restart_windows(mon, prm, tk, h_ring)
            if dt > 0.0:
                P[0, 0] += q_wind * dt  # the wind kept changing while nothing came
                P[1, 1] += q_wind * dt
            scal[0] = tk
            o_state[k, 0] = airspeed(x, v)
            continue
        scal[0] = tk
        q = q_wind * q_gain[0]
        P[0, 0] += q * dt
        P[1, 1] += q * dt

        h = airspeed_jacobian(x, v, H)
        if adaptive:
            _held_turned(tk, H, h_ring, mon)
        hph = H[0] * (P[0, 0] * H[0] + P[0, 1] * H[1]) + H[1] * (P[1, 0] * H[0] + P[1, 1] * H[1])
        decide = settled(tk, phase, settle_s) and ok  # not while the phase is ending
        pred[0] = h
        pvar[0] = hph + r_vel
        z_k = z[k]
        monitor_variables(
            k,
            tk,
            z_k,
            valid,
            pred,
            pvar,
            var_of_probe,
            n_per_var,
            prm,
            mon,
            mon_outs,
            evb,
            adaptive,
            decide,
            0,  # no variable measured but by its probes: none coasts
            scratch,
            res,
        )
        if res[2, 0] != 0.0:
            _start_wind(x, P, v, res[3, 0], p0_wind, heading_now)
        elif math.isfinite(res[0, 0]):
            _update(x, P, H, res[0, 0], res[1, 0] + r_vel, K)
        if adaptive:
            # The airspeed the update moved beyond the prediction (a wind change the data forced):
            # for the common-mode test and, summed, the prediction with the wind held, which
            # settles a dispute of every pitot (two drifting together: the monitor's HELD_BUCKETS).
            corr[0] = airspeed(x, v) - h
            note_corrections(mon, corr)
        if adaptive and decide:
            turned, turned_long = _windows_turned(tk, H, h_ring)
            common_mode(
                k,
                tk,
                corr,
                no_witness,
                var_of_probe,
                n_per_var,
                prm,
                mon,
                z_k,
                valid,
                mon_outs,
                evb,
                scratch,
                False,
                turned,
                not turned_long,
            )
        o_state[k, 0] = airspeed(x, v)
        for j in range(n_probes):
            o_isolated[k, j] = isolated[j]
    keep_alive(owned)
    return n


class WindEkf(MonitoredModel):
    """The adaptive FDI on the pitot-only model (airspeed probes only).

    Parameters
    ----------
    layout : ProbeLayout
        Airspeed probes only (``counts = (n, 0, 0)``).
    config : EngineConfig
        ``tas`` (probe noise, window, threshold), ``wind_sigma_m_s``, ``ground_velocity_sigma_m_s``,
        ``wind_initial_sigma_m_s``, ``min_airspeed_m_s``, ``gap_s``, ``silent_after_s``.

    Outputs: ``state[:, 0]`` is the predicted true airspeed after the update (the wind estimate is
    :attr:`wind`), alpha and beta are NaN, ``state[:, 3:5]`` the latest attitude.
    """

    name = "adaptive-ekf"
    model = MODEL_NAME
    _mode = kernel.MODE_ADAPTIVE
    held_confirm_s = WIND_HELD_CONFIRM_S

    def __init__(self, layout: ProbeLayout, config: EngineConfig | None = None) -> None:
        if layout.counts[0] < 1 or layout.counts[1] or layout.counts[2]:
            raise ValueError("the wind model takes airspeed probes only")
        self.layout = layout
        self.config = config or EngineConfig()
        # The wind model's corrections also carry its wind estimate settling through the turns
        # after a gust front (a wind change it observes only as the heading moves): half as much
        # again before a common error is called.
        self._probe_params = probe_parameters(layout, self.config, WIND_COMMON_MODE_FACTOR)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next step starts a new flight."""
        self.wind = np.zeros(2)
        self.P = np.diag(np.full(2, self.config.wind_initial_sigma_m_s**2))
        self._scal = np.array([np.nan, 0.0, -np.inf, np.nan, -np.inf])
        self._phase = np.array([0.0, np.nan, np.nan])
        self._h_ring = np.full((H_RING + 1, 3), np.nan)
        self._new_monitor()

    def run(self, batch: StepBatch) -> StepOutputs:
        """Process the steps of ``batch`` (which must carry ``velocity``)."""
        m, cfg = self._monitor, self.config
        velocity = batch.velocity if batch.velocity is not None else np.full((len(batch), 3), np.nan)
        landed = landed_steps(batch)
        heading = batch.heading if batch.heading is not None else np.full(len(batch), np.nan)
        fprm = np.array(
            [
                cfg.wind_sigma_m_s**2,
                cfg.ground_velocity_sigma_m_s**2,
                cfg.wind_initial_sigma_m_s**2,
                cfg.min_airspeed_m_s,
                cfg.gap_s,
                cfg.phase_hold_s,
                cfg.settle_s,
            ]
        )

        def advance(out: StepOutputs, start: int) -> int:
            return run_wind_steps(
                self._mode,
                batch.t[start:],
                batch.attitude[start:],
                batch.attitude_fresh[start:],
                heading[start:],
                batch.probes[start:],
                batch.probes_fresh[start:],
                velocity[start:],
                landed[start:],
                self._probe_params,
                fprm,
                self.wind,
                self.P,
                self._scal,
                self._phase,
                self._h_ring,
                m.arrays,
                m.counts,
                kernel_outputs(out, start),
                m.buffers,
            )

        return run_in_chunks(batch, self.layout, m, advance)


class PlainWindEkf(WindEkf):
    """Baseline on the pitot-only model: every pitot a measurement, equal R, no isolation."""

    name = "plain-ekf"
    _mode = kernel.MODE_PLAIN
