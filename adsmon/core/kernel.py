"""The compiled hot loop: equations 12-30 in scalar form, one IMU step after another.

:mod:`adsmon.core.kinematics` and :mod:`adsmon.core.reference` hold the same mathematics as readable
numpy; ``tests/test_kernel_vs_reference.py`` checks both agree to 1e-9. Everything here works on
preallocated arrays so that a step allocates nothing.

Discretisation (eqs. 17-22): the state is integrated with classical RK4, the input varying linearly
from the previous IMU sample to the current one; ``F`` and ``G`` are taken at the previous posterior
and the mid-step input. ``Phi = expm(F dt)`` and ``Psi = int_0^dt expm(F s) ds`` come from a Taylor
series after scaling ``F dt`` to an infinity norm of at most 0.5: the series stops at the first term
whose norm is below 1e-17, so its remainder is below 1e-17 too (the ratio of consecutive terms is
at most 0.5 / (n + 1)); squaring back doubles that bound per halving. ``Gamma = Psi G`` (eq. 22).
The measurement update (eqs. 23-25) is applied one scalar output at a time, each in Joseph form;
with ``H`` made of rows of the identity and a diagonal ``R`` this equals the batch update.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

# Event codes (same order as adsmon.core.types.EVENT_KINDS).
EV_ISOLATED = 0
EV_READMITTED = 1
EV_VARIABLE_LOST = 2
EV_VARIABLE_RESTORED = 3
EV_DATA_GAP = 4
EV_REJECTED_INPUT = 5
EV_FILTER_RESET = 6

# Counters (adsmon.core.engine.COUNT_NAMES).
C_REJECTED_IMU = 0
C_REJECTED_AIR = 1
C_REJECTED_ATTITUDE = 2
C_GAPS = 3
C_RESETS = 4
C_UNINITIALISED = 5
C_AIR_USED = 6
C_ATTITUDE_USED = 7
C_AIR_NO_VELOCITY = 8  # the wind model's airspeed samples with no ground velocity to compare
N_COUNTS = 9

# Fused multiply-add and reassociation in the pure arithmetic (never the no-NaN/no-inf
# assumptions: the loop must still see a diverged filter).
_ARITHMETIC = {"contract", "reassoc", "arcp", "nsz"}

MODE_ADAPTIVE = 0
MODE_PLAIN = 1

COS_FLOOR = 1e-3
#: Fusion weights use max(MSE, MSE_FLOOR_RATIO * R): a noise-free probe does not get an infinite weight.
MSE_FLOOR_RATIO = 1e-9
#: At most one rejected_input event per this many seconds (the counters hold every rejection).
REJECT_EVENT_SPACING_S = 1.0


#: A probe is silent after max(silent_after_s, SILENT_INTERVALS x its usual interval) without a reading.
SILENT_INTERVALS = 5.0


@njit(cache=True)
def note_fresh(last_fresh, j, t):
    """Probe j read at ``t``: ``last_fresh[j] = [t, mean interval]`` (an exponential average)."""
    prev = last_fresh[j, 0]
    if math.isfinite(prev):
        d = t - prev
        interval = last_fresh[j, 1]
        last_fresh[j, 1] = d if math.isnan(interval) else 0.9 * interval + 0.1 * d
    last_fresh[j, 0] = t


@njit(cache=True)
def is_silent(last_fresh, j, t, silent_s):
    """No reading of probe j for ``silent_s`` or five of its usual intervals, whichever is longer
    (a 1 Hz airspeed topic is not silent after a second); five times ``silent_s`` while its rate
    is not known yet (one reading so far)."""
    interval = last_fresh[j, 1]
    if interval != interval:
        limit = SILENT_INTERVALS * silent_s
    else:
        limit = max(silent_s, SILENT_INTERVALS * interval)
    return t - last_fresh[j, 0] > limit


@njit(cache=True)
def take_air_and_attitude(k, t, z, z_fresh, att, att_fresh, valid, last_fresh, last_att, counts):
    """The readings of step ``k``: ``valid[j]`` for each fresh, finite probe (noted fresh), the
    attitude taken into ``last_att`` if fresh and finite; non-finite ones counted as rejected.

    Returns ``(n_valid, att_ok, rejected)``.
    """
    rejected = False
    n_valid = 0
    for j in range(valid.shape[0]):
        valid[j] = False
        if z_fresh[k, j]:
            if math.isfinite(z[k, j]):
                valid[j] = True
                n_valid += 1
                note_fresh(last_fresh, j, t)
            else:
                counts[C_REJECTED_AIR] += 1
                rejected = True
    att_ok = False
    if att_fresh[k]:
        if math.isfinite(att[k, 0]) and math.isfinite(att[k, 1]):
            att_ok = True
            last_att[0] = att[k, 0]
            last_att[1] = att[k, 1]
            counts[C_ATTITUDE_USED] += 1
        else:
            counts[C_REJECTED_ATTITUDE] += 1
            rejected = True
    return n_valid, att_ok, rejected


@njit(cache=True)
def note_rejected(t, scal, ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n):
    """A ``rejected_input`` event, at most one per ``REJECT_EVENT_SPACING_S`` (``scal[2]``: the last)."""
    if not (t - scal[2] < REJECT_EVENT_SPACING_S):
        _event(
            ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n, t, EV_REJECTED_INPUT, -1, 0, np.nan, np.nan
        )
        scal[2] = t


@njit(cache=True)
def reset_window(j, ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, below_since):
    """Empty probe j's MSE window (re-admission then needs a full window of new readings)."""
    ring_cnt[j] = 0
    ring_pos[j] = 0
    ring_sum[j] = 0.0
    ring_fresh_pushes[j] = 0
    below_since[j] = np.nan


@njit(cache=True)
def restart_windows(ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, below_since, last_fresh, t):
    """After a data gap: every window empty, silence counted from ``t``."""
    for j in range(ring_cnt.shape[0]):
        reset_window(j, ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, below_since)
        if math.isfinite(last_fresh[j, 0]):
            last_fresh[j, 0] = t


@njit(cache=True)
def update_lost(
    var_of_probe, n_per_var, isolated, lost, t, ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n
):
    """``variable_lost`` when every probe of a variable is out, ``variable_restored`` when one is back."""
    for v in range(3):
        if n_per_var[v] == 0:
            continue
        all_out = True
        for j in range(var_of_probe.shape[0]):
            if var_of_probe[j] == v and not isolated[j]:
                all_out = False
        if all_out != lost[v]:
            lost[v] = all_out
            kind = EV_VARIABLE_LOST if all_out else EV_VARIABLE_RESTORED
            _event(ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n, t, kind, v, -1, np.nan, np.nan)


@njit(cache=True)
def next_health(isolated, below_since, mse, threshold, window_full, t, hysteresis, hold_s):
    """Isolation / re-admission decision for one probe (eq. 29 against T, with hysteresis).

    Parameters
    ----------
    isolated : bool
    below_since : float
        Time the MSE of an isolated probe went below ``hysteresis * threshold`` (NaN if not below).
    mse, threshold : float
    window_full : bool
        Decisions are made only on a full window.
    t, hysteresis, hold_s : float

    Returns
    -------
    isolated : bool
    below_since : float
    event : int
        -1 none, ``EV_ISOLATED`` or ``EV_READMITTED``.
    """
    if not window_full:
        return isolated, below_since, -1
    if not isolated:
        if mse > threshold:
            return True, np.nan, EV_ISOLATED
        return False, np.nan, -1
    if mse < hysteresis * threshold:
        if math.isnan(below_since):
            below_since = t
        if t - below_since >= hold_s:
            return False, np.nan, EV_READMITTED
        return True, below_since, -1
    return True, np.nan, -1


@njit(cache=True, inline="always")
def _guard_cos(c):
    if abs(c) >= COS_FLOOR:
        return c
    return COS_FLOOR if c >= 0.0 else -COS_FLOOR


@njit(cache=True, fastmath=_ARITHMETIC)
def _derivative(x, u, g, v_min, out):
    """out = f(x) + G(x) u (eqs. 12-16)."""
    v = max(x[0], v_min)
    sa, ca = math.sin(x[1]), math.cos(x[1])
    sb = math.sin(x[2])
    cb = _guard_cos(math.cos(x[2]))
    sp, cp = math.sin(x[3]), math.cos(x[3])
    st = math.sin(x[4])
    ct = _guard_cos(math.cos(x[4]))
    ax, ay, az, p, q, r = u[0], u[1], u[2], u[3], u[4], u[5]
    tb = sb / cb
    tt = st / ct
    out[0] = g * (-st * ca * cb + sp * ct * sb + cp * ct * sa * cb) + ax * ca * cb + ay * sb + az * sa * cb
    out[1] = (g * (cp * ct * ca + st * sa) + az * ca - ax * sa) / (v * cb) + q - tb * (p * ca + r * sa)
    out[2] = (
        (g * (st * ca * sb + sp * ct * cb - cp * ct * sa * sb) - ax * ca * sb + ay * cb - az * sa * sb) / v
        + p * sa
        - r * ca
    )
    out[3] = p + q * sp * tt + r * cp * tt
    out[4] = q * cp - r * sp


@njit(cache=True, fastmath=_ARITHMETIC)
def _jacobians(x, u, g, v_min, F, G):
    """F = d(f + G u)/dx (eq. 20) and G(x), written into F (5, 5) and G (5, 6)."""
    v = max(x[0], v_min)
    sa, ca = math.sin(x[1]), math.cos(x[1])
    sb = math.sin(x[2])
    cb = _guard_cos(math.cos(x[2]))
    sp, cp = math.sin(x[3]), math.cos(x[3])
    st = math.sin(x[4])
    ct = _guard_cos(math.cos(x[4]))
    ax, ay, az, p, q, r = u[0], u[1], u[2], u[3], u[4], u[5]
    tb = sb / cb
    tt = st / ct
    F[:, :] = 0.0
    F[0, 1] = g * (st * sa * cb + cp * ct * ca * cb) - ax * sa * cb + az * ca * cb
    F[0, 2] = g * (st * ca * sb + sp * ct * cb - cp * ct * sa * sb) - ax * ca * sb + ay * cb - az * sa * sb
    F[0, 3] = g * (cp * ct * sb - sp * ct * sa * cb)
    F[0, 4] = g * (-ct * ca * cb - sp * st * sb - cp * st * sa * cb)
    n_a = g * (cp * ct * ca + st * sa) + az * ca - ax * sa
    F[1, 0] = -n_a / (v * v * cb) if x[0] > v_min else 0.0
    F[1, 1] = (g * (-cp * ct * sa + st * ca) - az * sa - ax * ca) / (v * cb) - tb * (-p * sa + r * ca)
    F[1, 2] = n_a * sb / (v * cb * cb) - (p * ca + r * sa) / (cb * cb)
    F[1, 3] = -g * sp * ct * ca / (v * cb)
    F[1, 4] = g * (-cp * st * ca + ct * sa) / (v * cb)
    n_b = g * (st * ca * sb + sp * ct * cb - cp * ct * sa * sb) - ax * ca * sb + ay * cb - az * sa * sb
    F[2, 0] = -n_b / (v * v) if x[0] > v_min else 0.0
    F[2, 1] = (g * (-st * sa * sb - cp * ct * ca * sb) + ax * sa * sb - az * ca * sb) / v + p * ca + r * sa
    F[2, 2] = (
        g * (st * ca * cb - sp * ct * sb - cp * ct * sa * cb) - ax * ca * cb - ay * sb - az * sa * cb
    ) / v
    F[2, 3] = g * (cp * ct * cb + sp * ct * sa * sb) / v
    F[2, 4] = g * (ct * ca * sb - sp * st * cb + cp * st * sa * sb) / v
    F[3, 3] = (q * cp - r * sp) * tt
    F[3, 4] = (q * sp + r * cp) / (ct * ct)
    F[4, 3] = -q * sp - r * cp
    G[:, :] = 0.0
    G[0, 0] = ca * cb
    G[0, 1] = sb
    G[0, 2] = sa * cb
    G[1, 0] = -sa / (v * cb)
    G[1, 2] = ca / (v * cb)
    G[1, 3] = -tb * ca
    G[1, 4] = 1.0
    G[1, 5] = -tb * sa
    G[2, 0] = -ca * sb / v
    G[2, 1] = cb / v
    G[2, 2] = -sa * sb / v
    G[2, 3] = sa
    G[2, 5] = -ca
    G[3, 3] = 1.0
    G[3, 4] = sp * tt
    G[3, 5] = cp * tt
    G[4, 4] = cp
    G[4, 5] = -sp


@njit(cache=True, fastmath=_ARITHMETIC)
def _matmul5(A, B, out):
    for i in range(5):
        for j in range(5):
            s = 0.0
            for k in range(5):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@njit(cache=True, fastmath=_ARITHMETIC)
def transition(F, dt, Phi, Psi, term, tmp):
    """Phi = expm(F dt) and Psi = int_0^dt expm(F s) ds by scaled Taylor series (see module doc).

    Parameters
    ----------
    F : ndarray, shape (5, 5)
    dt : float
    Phi, Psi, term, tmp : ndarray, shape (5, 5)
        Outputs and workspace.
    """
    norm = 0.0
    for i in range(5):
        row = 0.0
        for j in range(5):
            row += abs(F[i, j])
        norm = max(norm, row)
    norm *= dt
    squarings = 0
    while norm > 0.5:
        norm *= 0.5
        squarings += 1
    h = dt / (2.0**squarings)
    for i in range(5):
        for j in range(5):
            e = 1.0 if i == j else 0.0
            term[i, j] = e
            Phi[i, j] = e
            Psi[i, j] = e * h
    n = 1
    while n < 40:
        _matmul5(term, F, tmp)
        tnorm = 0.0
        for i in range(5):
            for j in range(5):
                v = tmp[i, j] * h / n
                term[i, j] = v
                Phi[i, j] += v
                Psi[i, j] += v * h / (n + 1)
                tnorm = max(tnorm, abs(v))
        if tnorm < 1e-17:
            break
        n += 1
    for _ in range(squarings):
        # Psi(2h) = Psi(h) + Phi(h) Psi(h); Phi(2h) = Phi(h)^2
        _matmul5(Phi, Psi, tmp)
        for i in range(5):
            for j in range(5):
                Psi[i, j] += tmp[i, j]
        _matmul5(Phi, Phi, tmp)
        for i in range(5):
            for j in range(5):
                Phi[i, j] = tmp[i, j]


@njit(cache=True, fastmath=_ARITHMETIC)
def _predict(x, P, u_prev, u_now, dt, g, q_diag, q_air, v_min, ws):
    """Time update (eqs. 17-22) in place: x <- x_{k|k-1}, P <- P_{k|k-1}; ``q_air`` (per second)
    is the random walk of V_TAS, alpha, beta that gusts add (0: the paper's model)."""
    k1, k2, k3, k4, xt, um = ws.k1, ws.k2, ws.k3, ws.k4, ws.xt, ws.um
    for i in range(6):
        um[i] = 0.5 * (u_prev[i] + u_now[i])
    F, G = ws.F, ws.G
    _jacobians(x, um, g, v_min, F, G)
    _derivative(x, u_prev, g, v_min, k1)
    for i in range(5):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    _derivative(xt, um, g, v_min, k2)
    for i in range(5):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    _derivative(xt, um, g, v_min, k3)
    for i in range(5):
        xt[i] = x[i] + dt * k3[i]
    _derivative(xt, u_now, g, v_min, k4)
    for i in range(5):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    Phi, Psi, tmp, tmp2 = ws.Phi, ws.Psi, ws.tmp, ws.tmp2
    transition(F, dt, Phi, Psi, tmp, tmp2)
    Gam = ws.Gam
    for i in range(5):
        for j in range(6):
            s = 0.0
            for k in range(5):
                s += Psi[i, k] * G[k, j]
            Gam[i, j] = s
    # P <- Phi P Phi^T + Gamma Q Gamma^T
    _matmul5(Phi, P, tmp)
    for i in range(5):
        for j in range(i, 5):
            s = 0.0
            for k in range(5):
                s += tmp[i, k] * Phi[j, k]
            for k in range(6):
                s += Gam[i, k] * q_diag[k] * Gam[j, k]
            P[i, j] = s
            P[j, i] = s
    for i in range(3):
        P[i, i] += q_air[i] * dt


@njit(cache=True, fastmath=_ARITHMETIC)
def scalar_update(x, P, j, innovation, r, ws):
    """Measurement update of state ``j`` (h = e_j) in Joseph form (eqs. 23-25), in place."""
    K, AP = ws.K, ws.tmp
    s = P[j, j] + r
    for i in range(5):
        K[i] = P[i, j] / s
    for i in range(5):
        x[i] += K[i] * innovation
    # A = I - K e_j^T ; P <- A P A^T + r K K^T
    for i in range(5):
        for m in range(5):
            AP[i, m] = P[i, m] - K[i] * P[j, m]
    for i in range(5):
        for m in range(i, 5):
            v = AP[i, m] - AP[i, j] * K[m] + r * K[i] * K[m]
            P[i, m] = v
            P[m, i] = v


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _is_spd(P, L):
    """Cholesky test of symmetric positive definiteness (and finiteness)."""
    for i in range(5):
        for j in range(i + 1):
            s = P[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not (s > 0.0) or not math.isfinite(s):
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


_Ws = namedtuple(
    "_Ws", "k1 k2 k3 k4 xt um F G Phi Psi tmp tmp2 Gam K innov w xp"
)  # preallocated scratch arrays of one kernel call


@njit(cache=True)
def _reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated):
    """Filter state from the latest measurements: per variable the mean of its healthy probes."""
    for v in range(3):
        s_ok, n_ok, s_all, n_all = 0.0, 0, 0.0, 0
        for j in range(var_of_probe.shape[0]):
            if var_of_probe[j] == v and math.isfinite(last_z[j]):
                s_all += last_z[j]
                n_all += 1
                if not isolated[j]:
                    s_ok += last_z[j]
                    n_ok += 1
        if n_ok > 0:
            x[v] = s_ok / n_ok
        elif n_all > 0:
            x[v] = s_all / n_all
        else:
            x[v] = 0.0
    x[3] = last_att[0]
    x[4] = last_att[1]
    for i in range(5):
        for j in range(5):
            P[i, j] = p0_diag[i] if i == j else 0.0


@njit(cache=True)
def _ready(last_z, last_att, var_of_probe, n_per_var):
    """True once attitude and at least one reading of every monitored variable are known."""
    if not (math.isfinite(last_att[0]) and math.isfinite(last_att[1])):
        return False
    for v in range(3):
        if n_per_var[v] == 0:
            continue
        found = False
        for j in range(var_of_probe.shape[0]):
            if var_of_probe[j] == v and math.isfinite(last_z[j]):
                found = True
        if not found:
            return False
    return True


@njit(cache=True)
def run_steps(
    mode,
    t,
    imu,
    att,
    att_fresh,
    z,
    z_fresh,
    grav,
    var_of_probe,
    n_per_var,
    r_probe,
    window,
    thr_mult,
    thr_abs,
    hysteresis,
    hold_s,
    r_att,
    q_diag,
    q_air,
    p0_diag,
    v_min,
    gap_s,
    silent_s,
    x,
    P,
    u_prev,
    scal,
    ring,
    ring_pos,
    ring_cnt,
    ring_sum,
    ring_fresh_pushes,
    isolated,
    below_since,
    lost,
    last_z,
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
    """Run the FDI over ``len(t)`` IMU steps; state arrays are updated in place.

    ``scal`` holds ``[t_prev, initialised, t_last_reject_event]``. Outputs are rows of the ``o_*``
    arrays; events are appended to the ``ev_*`` buffers. Returns the number of steps done: fewer
    than ``len(t)`` only when the event buffers are nearly full (the caller drains and calls again).
    """
    n = t.shape[0]
    n_probes = var_of_probe.shape[0]
    cap = ev_t.shape[0]
    per_step_events = n_probes + 8
    ws = _make_workspace(n_probes)
    valid = np.zeros(n_probes, dtype=np.bool_)
    uk = np.empty(6)
    for k in range(n):
        if ev_n[0] + per_step_events > cap:
            return k
        tk = t[k]
        rejected = False
        imu_ok = True
        for i in range(6):
            if not math.isfinite(imu[k, i]):
                imu_ok = False
        if imu_ok:
            for i in range(6):
                uk[i] = imu[k, i]
        else:
            counts[C_REJECTED_IMU] += 1
            rejected = True
            for i in range(6):
                uk[i] = u_prev[i]
        n_valid, att_ok, air_rejected = take_air_and_attitude(
            k, tk, z, z_fresh, att, att_fresh, valid, last_fresh, last_att, counts
        )
        counts[C_AIR_USED] += n_valid
        if rejected or air_rejected:
            note_rejected(tk, scal, ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n)
        for j in range(n_probes):
            if valid[j]:
                last_z[j] = z[k, j]
        if imu_ok and not math.isfinite(u_prev[0]):
            for i in range(6):
                u_prev[i] = uk[i]

        if scal[1] == 0.0:
            if imu_ok and _ready(last_z, last_att, var_of_probe, n_per_var):
                _reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated)
                scal[1] = 1.0
                scal[0] = tk
                for i in range(6):
                    u_prev[i] = uk[i]
                _write_outputs(k, x, isolated, o_state, o_isolated)
            else:
                counts[C_UNINITIALISED] += 1
            continue

        dt = tk - scal[0]
        if not (dt > 0.0) or dt > gap_s:
            counts[C_GAPS] += 1
            _event(
                ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n, tk, EV_DATA_GAP, -1, 0, np.nan, np.nan
            )
            _reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated)
            restart_windows(ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, below_since, last_fresh, tk)
            scal[0] = tk
            for i in range(6):
                u_prev[i] = uk[i]
            _write_outputs(k, x, isolated, o_state, o_isolated)
            continue

        _predict(x, P, u_prev, uk, dt, grav[k], q_diag, q_air, v_min, ws)
        xp = ws.xp
        for i in range(5):
            xp[i] = x[i]

        # Monitor (eqs. 27-29): innovation against the prediction, windowed mean square.
        for j in range(n_probes):
            v = var_of_probe[j]
            ve = P[v, v] + r_probe[j]
            thr = thr_abs[j] if thr_abs[j] > 0.0 else thr_mult[j] * ve
            o_thr[k, j] = thr
            if valid[j]:
                innov = z[k, j] - x[v]
                ws.innov[j] = innov
                o_innov[k, j] = innov
                _push(ring, ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, window, j, innov * innov)
            mse = ring_sum[j] / ring_cnt[j] if ring_cnt[j] > 0 else np.nan
            o_mse[k, j] = mse
            if mode == MODE_ADAPTIVE and valid[j]:
                iso, bs, ev = next_health(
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
                    _event(ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n, tk, ev, v, j, mse, thr)
            elif mode == MODE_ADAPTIVE and not isolated[j] and is_silent(last_fresh, j, tk, silent_s):
                # A silent probe (dropout) is out; its window restarts so that re-admission needs a
                # full window of new readings. The event carries no MSE.
                isolated[j] = True
                reset_window(j, ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, below_since)
                _event(
                    ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n, tk, EV_ISOLATED, v, j, np.nan, thr
                )
        if mode == MODE_ADAPTIVE:
            update_lost(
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

        # Fusion (eq. 30) and update (eqs. 23-25).
        for v in range(3):
            if mode == MODE_ADAPTIVE:
                sw, swz, sw2r = 0.0, 0.0, 0.0
                for j in range(n_probes):
                    if var_of_probe[j] == v and valid[j] and not isolated[j]:
                        basis = o_mse[k, j] if ring_cnt[j] > 0 else P[v, v] + r_probe[j]
                        w = 1.0 / max(basis, MSE_FLOOR_RATIO * r_probe[j])
                        ws.w[j] = w
                        sw += w
                        swz += w * ws.innov[j]
                        sw2r += w * w * r_probe[j]
                if sw > 0.0:
                    for j in range(n_probes):
                        if var_of_probe[j] == v and valid[j] and not isolated[j]:
                            o_weight[k, j] = ws.w[j] / sw
                    o_fused[k, v] = xp[v] + swz / sw  # eq. 30: sum(w z) / sum(w)
                    innov_f = o_fused[k, v] - x[v]  # x[v] may already hold earlier scalar updates
                    scalar_update(x, P, v, innov_f, sw2r / (sw * sw), ws)
            else:
                sz, nz = 0.0, 0
                for j in range(n_probes):
                    if var_of_probe[j] == v and valid[j]:
                        sz += z[k, j]
                        nz += 1
                        o_weight[k, j] = 1.0
                        scalar_update(x, P, v, z[k, j] - x[v], r_probe[j], ws)
                if nz > 0:
                    o_fused[k, v] = sz / nz
                    for j in range(n_probes):
                        if var_of_probe[j] == v and valid[j]:
                            o_weight[k, j] = 1.0 / nz
        if att_ok:
            scalar_update(x, P, 3, _wrap(att[k, 0] - x[3]), r_att[0], ws)
            scalar_update(x, P, 4, att[k, 1] - x[4], r_att[1], ws)
        x[3] = _wrap(x[3])

        healthy = _is_spd(P, ws.tmp2)
        for i in range(5):
            if not math.isfinite(x[i]):
                healthy = False
        if not healthy:
            counts[C_RESETS] += 1
            _event(
                ev_t,
                ev_kind,
                ev_var,
                ev_probe,
                ev_mse,
                ev_thr,
                ev_n,
                tk,
                EV_FILTER_RESET,
                -1,
                0,
                np.nan,
                np.nan,
            )
            _reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated)
        scal[0] = tk
        for i in range(6):
            u_prev[i] = uk[i]
        _write_outputs(k, x, isolated, o_state, o_isolated)
    return n


@njit(cache=True)
def _write_outputs(k, x, isolated, o_state, o_isolated):
    for i in range(5):
        o_state[k, i] = x[i]
    for j in range(isolated.shape[0]):
        o_isolated[k, j] = isolated[j]


@njit(cache=True)
def _push(ring, ring_pos, ring_cnt, ring_sum, ring_fresh_pushes, window, j, value):
    """Add one squared innovation to probe j's window, O(1); exact re-sum once per window length."""
    w = window[j]
    pos = ring_pos[j]
    if ring_cnt[j] < w:
        ring_cnt[j] += 1
        ring_sum[j] += value
    else:
        ring_sum[j] += value - ring[j, pos]
    ring[j, pos] = value
    ring_pos[j] = (pos + 1) % w
    ring_fresh_pushes[j] += 1
    if ring_fresh_pushes[j] >= w:
        # Subtracting old values drifts; re-adding the window bounds the error.
        s = 0.0
        for i in range(ring_cnt[j]):
            s += ring[j, i]
        ring_sum[j] = s
        ring_fresh_pushes[j] = 0
    if ring_sum[j] < 0.0:
        ring_sum[j] = 0.0


@njit(cache=True)
def _event(ev_t, ev_kind, ev_var, ev_probe, ev_mse, ev_thr, ev_n, t, kind, var, probe_col, mse, thr):
    i = ev_n[0]
    ev_t[i] = t
    ev_kind[i] = kind
    ev_var[i] = var
    ev_probe[i] = probe_col
    ev_mse[i] = mse
    ev_thr[i] = thr
    ev_n[0] = i + 1


@njit(cache=True)
def _make_workspace(n_probes):
    return _Ws(
        np.empty(5),
        np.empty(5),
        np.empty(5),
        np.empty(5),
        np.empty(5),
        np.empty(6),
        np.empty((5, 5)),
        np.empty((5, 6)),
        np.empty((5, 5)),
        np.empty((5, 5)),
        np.empty((5, 5)),
        np.empty((5, 5)),
        np.empty((5, 6)),
        np.empty(5),
        np.zeros(n_probes),
        np.zeros(n_probes),
        np.empty(5),
    )
