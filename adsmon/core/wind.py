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
heading (a wind does not turn with the aircraft; a pitot error does). Below a ground speed of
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
from .config import EngineConfig
from .engine import MonitorState, output_views, probe_parameters, run_in_chunks
from .types import ProbeLayout, StepBatch, StepOutputs

MODEL_NAME = "wind (GPS ground velocity and a wind estimate predict the pitots)"


@njit(cache=True)
def airspeed(wind, velocity):
    """True airspeed predicted from the wind ``[w_N, w_E]`` and ground velocity ``[v_N, v_E, v_D]``, m/s."""
    a_n = velocity[0] - wind[0]
    a_e = velocity[1] - wind[1]
    return math.sqrt(a_n * a_n + a_e * a_e + velocity[2] * velocity[2])


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def run_wind_steps(
    mode,
    t,
    att,
    att_fresh,
    z,
    z_fresh,
    vel,
    r_probe,
    window,
    thr_mult,
    thr_abs,
    hysteresis,
    hold_s,
    q_wind,
    r_vel,
    p0_wind,
    min_airspeed,
    gap_s,
    silent_s,
    x,
    P,
    scal,
    ring,
    ring_pos,
    ring_cnt,
    ring_sum,
    ring_fresh_pushes,
    isolated,
    below_since,
    lost,
    last_att,
    last_fresh,
    counts,
    o_state,
    o_fused,
    o_innov,
    o_mse,
    o_thr,
    o_weight,
    o_isolated,
    ev_t,
    ev_kind,
    ev_var,
    ev_probe,
    ev_mse,
    ev_thr,
    ev_n,
):  # noqa: PLR0913 - the compiled kernel takes flat arrays only
    """Run the pitot-only FDI over ``len(t)`` steps; state arrays are updated in place.

    ``scal`` holds ``[t_prev, initialised, t_last_reject_event]``; every probe is an airspeed probe.
    Returns the number of steps done (fewer when the event buffers are nearly full).
    """
    n = t.shape[0]
    n_probes = r_probe.shape[0]
    cap = ev_t.shape[0]
    per_step_events = n_probes + 4
    var_of_probe = np.zeros(n_probes, dtype=np.int64)  # every probe an airspeed probe
    n_per_var = np.zeros(3, dtype=np.int64)
    n_per_var[0] = n_probes
    valid = np.zeros(n_probes, dtype=np.bool_)
    innov = np.zeros(n_probes)
    w = np.zeros(n_probes)
    H = np.zeros(2)
    K = np.zeros(2)
    v = np.zeros(3)
    for k in range(n):
        if ev_n[0] + per_step_events > cap:
            return k
        tk = t[k]
        n_valid, _, rejected = kernel.take_air_and_attitude(
            k, tk, z, z_fresh, att, att_fresh, valid, last_fresh, last_att, counts
        )
        if rejected:
            kernel.note_rejected(tk, scal, ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n)
        vel_ok = math.isfinite(vel[k, 0]) and math.isfinite(vel[k, 1]) and math.isfinite(vel[k, 2])
        for i in range(3):
            v[i] = vel[k, i]
        o_state[k, 1] = np.nan
        o_state[k, 2] = np.nan
        o_state[k, 3] = last_att[0]
        o_state[k, 4] = last_att[1]
        counts[kernel.C_AIR_USED if vel_ok else kernel.C_AIR_NO_VELOCITY] += n_valid

        if scal[1] == 0.0:
            if vel_ok and n_valid:
                # Start with the wind along the track that explains the mean reading: the cross
                # component is not observed yet (it barely changes the airspeed).
                mean = 0.0
                for j in range(n_probes):
                    if valid[j]:
                        mean += z[k, j]
                mean /= n_valid
                v_h = math.hypot(v[0], v[1])
                z_h = math.sqrt(max(mean * mean - v[2] * v[2], 0.0))
                scale = 1.0 - z_h / v_h if v_h > 1e-3 else 0.0
                x[0] = v[0] * scale
                x[1] = v[1] * scale
                P[0, 0], P[0, 1], P[1, 0], P[1, 1] = p0_wind, 0.0, 0.0, p0_wind
                scal[1] = 1.0
                scal[0] = tk
                o_state[k, 0] = airspeed(x, v)
            else:
                counts[kernel.C_UNINITIALISED] += 1
                o_state[k, 0] = np.nan
            for j in range(n_probes):
                o_isolated[k, j] = isolated[j]
            continue

        dt = tk - scal[0]
        if not (dt > 0.0) or dt > gap_s:
            counts[kernel.C_GAPS] += 1
            kernel._event(
                ev_t,
                ev_kind,
                ev_var,
                ev_probe,
                ev_mse,
                ev_thr,
                ev_n,
                tk,
                kernel.EV_DATA_GAP,
                -1,
                0,
                np.nan,
                np.nan,
            )
            kernel.restart_windows(
                ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, below_since, last_fresh, tk
            )
            if dt > 0.0:
                P[0, 0] += q_wind * dt  # the wind kept changing while nothing came
                P[1, 1] += q_wind * dt
            scal[0] = tk
            o_state[k, 0] = airspeed(x, v) if vel_ok else np.nan
            for j in range(n_probes):
                o_isolated[k, j] = isolated[j]
            continue
        scal[0] = tk
        P[0, 0] += q_wind * dt
        P[1, 1] += q_wind * dt

        h = airspeed_jacobian(x, v, H) if vel_ok else np.nan
        # Moving over the ground, not the predicted airspeed: a stuck-at-zero pitot on a flying
        # aircraft must not switch its own monitoring off by making that prediction small, and on
        # the ground or hovering a pitot reads gusts that no wind model follows.
        monitored = vel_ok and math.hypot(v[0], v[1]) >= min_airspeed
        hph = H[0] * (P[0, 0] * H[0] + P[0, 1] * H[1]) + H[1] * (P[1, 0] * H[0] + P[1, 1] * H[1])
        for j in range(n_probes):
            ve = hph + r_probe[j] + r_vel
            thr = thr_abs[j] if thr_abs[j] > 0.0 else thr_mult[j] * ve
            if monitored:
                o_thr[k, j] = thr
            if monitored and valid[j]:
                innov[j] = z[k, j] - h
                o_innov[k, j] = innov[j]
                kernel._push(ring, ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, window, j, innov[j] ** 2)
            mse = ring_sum[j] / ring_cnt[j] if ring_cnt[j] > 0 else np.nan
            o_mse[k, j] = mse
            if mode != kernel.MODE_ADAPTIVE:
                continue
            if monitored and valid[j]:
                iso, bs, ev = kernel.next_health(
                    isolated[j],
                    below_since[j],
                    mse,
                    thr,
                    ring_cnt[j] >= window[j],
                    tk,
                    hysteresis[j],
                    hold_s[j],
                )
                isolated[j] = iso
                below_since[j] = bs
                if ev >= 0:
                    kernel._event(
                        ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n, tk, ev, 0, j, mse, thr
                    )
            elif not isolated[j] and kernel.is_silent(last_fresh, j, tk, silent_s):
                isolated[j] = True
                kernel.reset_window(j, ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, below_since)
                kernel._event(
                    ev_t,
                    ev_kind,
                    ev_var,
                    ev_probe,
                    ev_mse,
                    ev_thr,
                    ev_n,
                    tk,
                    kernel.EV_ISOLATED,
                    0,
                    j,
                    np.nan,
                    thr,
                )
        if mode == kernel.MODE_ADAPTIVE:
            kernel.update_lost(
                var_of_probe,
                n_per_var,
                isolated,
                lost,
                tk,
                ev_t,
                ev_kind,
                ev_var,
                ev_probe,
                ev_mse,
                ev_thr,
                ev_n,
            )

        if monitored:
            if mode == kernel.MODE_ADAPTIVE:
                sw, swi, sw2r = 0.0, 0.0, 0.0
                for j in range(n_probes):
                    if valid[j] and not isolated[j]:
                        basis = o_mse[k, j] if ring_cnt[j] > 0 else hph + r_probe[j] + r_vel
                        w[j] = 1.0 / max(basis, kernel.MSE_FLOOR_RATIO * r_probe[j])
                        sw += w[j]
                        swi += w[j] * innov[j]
                        sw2r += w[j] * w[j] * r_probe[j]
                if sw > 0.0:
                    for j in range(n_probes):
                        if valid[j] and not isolated[j]:
                            o_weight[k, j] = w[j] / sw
                    o_fused[k, 0] = h + swi / sw  # eq. 30
                    _update(x, P, H, swi / sw, sw2r / (sw * sw) + r_vel, K)
            else:
                sz, nz = 0.0, 0
                for j in range(n_probes):
                    if valid[j]:
                        sz += z[k, j]
                        nz += 1
                        h_j = airspeed_jacobian(x, v, H)
                        _update(x, P, H, z[k, j] - h_j, r_probe[j] + r_vel, K)
                if nz > 0:
                    o_fused[k, 0] = sz / nz
                    for j in range(n_probes):
                        if valid[j]:
                            o_weight[k, j] = 1.0 / nz
        o_state[k, 0] = airspeed(x, v) if vel_ok else np.nan
        for j in range(n_probes):
            o_isolated[k, j] = isolated[j]
    return n


class WindEkf:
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

    def __init__(self, layout: ProbeLayout, config: EngineConfig | None = None) -> None:
        if layout.counts[0] < 1 or layout.counts[1] or layout.counts[2]:
            raise ValueError("the wind model takes airspeed probes only")
        self.layout = layout
        self.config = config or EngineConfig()
        self._probe_params = probe_parameters(layout, self.config)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next step starts a new flight."""
        self.wind = np.zeros(2)
        self.P = np.diag(np.full(2, self.config.wind_initial_sigma_m_s**2))
        self._scal = np.array([np.nan, 0.0, -np.inf])
        self._monitor = MonitorState(self.layout.n_probes, int(self._probe_params[1].max(initial=2)))
        self.isolated = self._monitor.isolated

    @property
    def counts(self) -> dict[str, int]:
        return self._monitor.count_dict()

    def run(self, batch: StepBatch) -> StepOutputs:
        """Process the steps of ``batch`` (which must carry ``velocity``)."""
        m, cfg = self._monitor, self.config
        velocity = batch.velocity if batch.velocity is not None else np.full((len(batch), 3), np.nan)

        def advance(out: StepOutputs, start: int) -> int:
            return run_wind_steps(
                self._mode,
                batch.t[start:],
                batch.attitude[start:],
                batch.attitude_fresh[start:],
                batch.probes[start:],
                batch.probes_fresh[start:],
                velocity[start:],
                *self._probe_params,
                cfg.wind_sigma_m_s**2,
                cfg.ground_velocity_sigma_m_s**2,
                cfg.wind_initial_sigma_m_s**2,
                cfg.min_airspeed_m_s,
                cfg.gap_s,
                cfg.silent_after_s,
                self.wind,
                self.P,
                self._scal,
                *m.windows(),
                m.last_att,
                m.last_fresh,
                m.counts,
                *output_views(out, start),
                *m.buffers,
            )

        return run_in_chunks(batch, self.layout, m, advance)


class PlainWindEkf(WindEkf):
    """Baseline on the pitot-only model: every pitot a measurement, equal R, no isolation."""

    name = "plain-ekf"
    _mode = kernel.MODE_PLAIN
