"""The compiled hot loop of the five-state model: equations 12-30 in scalar form, one IMU step after another.

The paper's state ``[V_TAS, alpha, beta, phi, theta]`` is augmented with the IMU's biases
``[b_Ax, b_Ay, b_Az, b_p, b_q, b_r]`` (the lambda terms of Lu et al., IEEE TCST 2020): the kinematics
are driven by the measured input minus the estimated bias, and the biases follow a slow random walk.
Earth rotation and transport rate are not modelled; the bias states absorb them.

:mod:`adsmon.core.kinematics` and :mod:`adsmon.core.reference` hold the same mathematics as readable
numpy; ``tests/test_kernel_vs_reference.py`` checks both agree. The probe monitor (windowed MSE, noise
calibration, isolation, mismatch, fusion) is :mod:`adsmon.core.monitor`, shared with every model.
Everything here works on preallocated arrays so that a step allocates nothing.

Discretisation (eqs. 17-22): the state is integrated with classical RK4, the input varying linearly
from the previous IMU sample to the current one; ``F`` and ``G`` are taken at the previous posterior
and the mid-step input. ``Phi = expm(F dt)`` and ``Psi = int_0^dt expm(F s) ds`` of the air and
attitude block come from a Taylor series after scaling ``F dt`` to an infinity norm of at most 0.5:
the series stops at the first term whose norm is below 1e-17, so its remainder is below 1e-17 too;
squaring back doubles that bound per halving. ``Gamma = Psi G`` (eq. 22). The bias block's
transition is exact and free: with ``F = [[F_x, -G], [0, 0]]``, ``expm(F dt) = [[Phi, -Gamma], [0, I]]``.
The measurement update (eqs. 23-25) is applied one scalar output at a time, each in Joseph form.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from . import lift as lift_
from . import monitor as mon_
from .borrow import borrowed, keep_alive
from .monitor import (
    C_AIR_USED,
    C_GAPS,
    C_NOT_MONITORED,
    C_REJECTED_IMU,
    C_RESETS,
    C_UNINITIALISED,
    D_LANDED,
    D_SLOW,
    EV_DATA_GAP,
    EV_FILTER_RESET,
    event,
)

# Fused multiply-add and reassociation (never the no-NaN/no-inf assumptions: the loop must still
# see a diverged filter).
_ARITHMETIC = mon_.ARITHMETIC

#: Steps between two full tests of the covariance's positive definiteness (see run_steps).
CHOLESKY_EVERY = 8
#: The variables the lift relation measures without their probes (bits: alpha), which may coast on
#: it, while its fit is ready, when every vane is in a dispute (:data:`adsmon.core.monitor.COAST_S`).
#: Beta's side-force relation is too weak for it: coasting it lost 3 % biases in turbulence.
COAST_LIFT = 0b010

MODE_ADAPTIVE = 0
MODE_PLAIN = 1

#: States: V_TAS, alpha, beta, phi, theta, then the six IMU biases.
NX = 11
COS_FLOOR = 1e-3


@njit(cache=True, error_model="numpy", inline="always")
def _guard_cos(c):
    if abs(c) >= COS_FLOOR:
        return c
    return COS_FLOOR if c >= 0.0 else -COS_FLOOR


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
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


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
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


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
def _matmul5(A, B, out):
    for i in range(5):
        for j in range(5):
            s = 0.0
            for k in range(5):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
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


@njit(cache=True, error_model="numpy")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
def _predict(x, P, u_prev, u_now, dt, g, q_diag, q_air, q_bias, v_min, ws):
    """Time update (eqs. 17-22) of the augmented state in place: x <- x_{k|k-1}, P <- P_{k|k-1}.

    ``q_diag`` (6,) is the IMU noise variance per sample, ``q_air`` (3,) the random walk of V_TAS,
    alpha, beta per second (the adaptive process noise), ``q_bias`` (6,) the biases' per second.
    """
    k1, k2, k3, k4, xt, um, uc0, uc1 = ws.k1, ws.k2, ws.k3, ws.k4, ws.xt, ws.um, ws.uc0, ws.uc1
    for i in range(6):
        uc0[i] = u_prev[i] - x[5 + i]
        uc1[i] = u_now[i] - x[5 + i]
        um[i] = 0.5 * (uc0[i] + uc1[i])
    F, G = ws.F, ws.G
    _jacobians(x, um, g, v_min, F, G)
    _derivative(x, uc0, g, v_min, k1)
    for i in range(5):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    _derivative(xt, um, g, v_min, k2)
    for i in range(5):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    _derivative(xt, um, g, v_min, k3)
    for i in range(5):
        xt[i] = x[i] + dt * k3[i]
    _derivative(xt, uc1, g, v_min, k4)
    for i in range(5):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    Phi, Psi, tmp, tmp2 = ws.Phi, ws.Psi, ws.tmp, ws.tmp2
    transition(F, dt, Phi, Psi, tmp, tmp2)
    Gam, Nb, Mb = ws.Gam, ws.Nb, ws.Mb
    for i in range(5):
        for j in range(6):
            s = 0.0
            for k in range(5):
                s += Psi[i, k] * G[k, j]
            Gam[i, j] = s
    # Phi_full = [[Phi, -Gam], [0, I]]: N = Phi Pxx - Gam Pbx, M = Phi Pxb - Gam Pbb.
    for i in range(5):
        for j in range(NX):
            s = 0.0
            for k in range(5):
                s += Phi[i, k] * P[k, j]
            for k in range(6):
                s -= Gam[i, k] * P[5 + k, j]
            if j < 5:
                Nb[i, j] = s
            else:
                Mb[i, j - 5] = s
    # Pxx <- N Phi' - M Gam' + Gam Q Gam'; Pxb <- M; Pbb <- Pbb + q_bias dt.
    for i in range(5):
        for j in range(i, 5):
            s = 0.0
            for k in range(5):
                s += Nb[i, k] * Phi[j, k]
            for k in range(6):
                s += (Gam[i, k] * q_diag[k] - Mb[i, k]) * Gam[j, k]
            P[i, j] = s
            P[j, i] = s
        for j in range(6):
            P[i, 5 + j] = Mb[i, j]
            P[5 + j, i] = Mb[i, j]
    for i in range(3):
        P[i, i] += q_air[i] * dt
    for i in range(6):
        P[5 + i, 5 + i] += q_bias[i] * dt


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
def scalar_update(x, P, j, innovation, r, K, AP):
    """Measurement update of state ``j`` (h = e_j) in Joseph form (eqs. 23-25), in place.

    ``K`` (11,) and ``AP`` (11, 11) are workspace; ``P`` is symmetric.
    """
    s = P[j, j] + r
    p_j = AP[0]  # row j of P before the update (P is overwritten in place)
    for i in range(NX):
        p_j[i] = P[j, i]
        K[i] = p_j[i] / s
    for i in range(NX):
        x[i] += K[i] * innovation
    # A = I - K e_j^T ; P <- A P A^T + r K K^T, with (A P)[i, m] = P[i, m] - K[i] P[j, m]: one pass
    # over the upper triangle, which the rows before i have not written.
    for i in range(NX):
        ap_ij = p_j[i] - K[i] * p_j[j]
        for m in range(i, NX):
            v = (P[i, m] - K[i] * p_j[m]) - ap_ij * K[m] + r * K[i] * K[m]
            P[i, m] = v
            P[m, i] = v


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
def _looks_spd(P):
    """Necessary conditions of positive definiteness, in O(n^2): finite positive diagonal and every
    2x2 principal minor positive."""
    n = P.shape[0]
    for i in range(n):
        if not (P[i, i] > 0.0) or not math.isfinite(P[i, i]):
            return False
        for j in range(i):
            if not (P[i, j] * P[i, j] < P[i, i] * P[j, j]):
                return False
    return True


@njit(cache=True, error_model="numpy", fastmath=_ARITHMETIC)
def _is_spd(P, L):
    """Cholesky test of symmetric positive definiteness (and finiteness)."""
    n = P.shape[0]
    for i in range(n):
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
    "_Ws",
    "k1 k2 k3 k4 xt um uc0 uc1 F G Phi Psi tmp tmp2 Gam Nb Mb K AP L xp res pred pvar corr qd lift wit given",
)  # preallocated scratch arrays of one kernel call


@njit(cache=True, error_model="numpy")
def _make_workspace(n_probes):
    return _Ws(
        np.empty(5),
        np.empty(5),
        np.empty(5),
        np.empty(5),
        np.empty(5),
        np.empty(6),
        np.empty(6),
        np.empty(6),
        np.empty((5, 5)),
        np.empty((5, 6)),
        np.empty((5, 5)),
        np.empty((5, 5)),
        np.empty((5, 5)),
        np.empty((5, 5)),
        np.empty((5, 6)),
        np.empty((5, 5)),
        np.empty((5, 6)),
        np.empty(NX),
        np.empty((NX, NX)),
        np.empty((NX, NX)),
        np.empty(NX),
        np.empty((6, 3)),
        np.empty(3),
        np.empty(3),
        np.empty(3),
        np.empty(6),
        np.empty((3, 2)),
        np.empty((2, 3)),
        np.zeros(3),
    )


@njit(cache=True, error_model="numpy")
def _healthy_read(v, var_of_probe, valid, isolated):
    """How many healthy probes of variable v were read this step."""
    n = 0
    for j in range(var_of_probe.shape[0]):
        if var_of_probe[j] == v and valid[j] and not isolated[j]:
            n += 1
    return n


@njit(cache=True, error_model="numpy")
def consolidated(v, last_z, var_of_probe, isolated, scratch):
    """Median of variable v's latest readings, healthy probes first (NaN if none)."""
    for healthy_only in (True, False):
        m = 0
        for j in range(var_of_probe.shape[0]):
            if var_of_probe[j] == v and math.isfinite(last_z[j]) and not (healthy_only and isolated[j]):
                scratch[m] = last_z[j]
                m += 1
        if m > 0:
            return mon_.median(scratch, m)
    return np.nan


@njit(cache=True, error_model="numpy")
def reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated, keep_bias, scratch):
    """Filter state from the latest measurements: per variable the median of its healthy probes.

    ``keep_bias``: the IMU bias estimates and their covariance survive (a gap or a new monitored
    phase does not change the IMU); otherwise they restart at zero.
    """
    for v in range(3):
        c = consolidated(v, last_z, var_of_probe, isolated, scratch)
        x[v] = c if math.isfinite(c) else 0.0
    x[3] = last_att[0]
    x[4] = last_att[1]
    for i in range(NX):
        for j in range(NX):
            if i < 5 or j < 5 or not keep_bias:
                P[i, j] = p0_diag[i] if i == j else 0.0
    if not keep_bias:
        for i in range(5, NX):
            x[i] = 0.0


@njit(cache=True, error_model="numpy")
def restart_variable(x, P, v, value, p0_diag):
    """A model mismatch on variable v: its state restarts at ``value`` with its initial uncertainty."""
    x[v] = value
    for i in range(NX):
        P[v, i] = 0.0
        P[i, v] = 0.0
    P[v, v] = p0_diag[v]


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy", nogil=True)
def run_steps(
    mode,
    t,
    imu,
    att,
    att_fresh,
    z,
    z_fresh,
    grav,
    landed,
    var_of_probe,
    n_per_var,
    prm,
    fprm,
    state,
    mon,
    counts,
    outs,
    evb,
):
    """Run the FDI over ``len(t)`` IMU steps; state arrays are updated in place.

    Parameters
    ----------
    landed : ndarray of bool, shape (n,)
        The source's landed state (all False when it has none).
    prm : tuple
        The monitor's per-probe parameters (:func:`adsmon.core.monitor.monitor_variables`).
    fprm : tuple
        ``(r_att (2,), q_diag (6,), q_air (3,), q_bias (6,), p0_diag (11,), scalars)`` with scalars
        ``[v_min, gap_s, min_airspeed, phase_hold_s, settle_s, lift_alpha]``.
    state : tuple
        ``(x (11,), P (11, 11), u_prev (6,), scal, phase (2,), imu_var (6,), imu_count (1,),
        lift (N_LIFT,))``; ``scal = [t_prev, initialised, t_last_reject_event, steps since the full
        covariance test]``; ``lift`` the lift relation's fit (:mod:`adsmon.core.lift`).
    outs : tuple
        Output arrays (``o_state (n, 5), o_bias (n, 6)``, the monitor's rows of
        :func:`adsmon.core.engine.output_views`, ``o_isolated, o_q_gain (n, 3)``).

    Returns the number of steps done: fewer than ``len(t)`` only when the event buffers are nearly
    full (the caller drains and calls again).
    """
    # Everything below runs on borrowed views (no reference counting): the caller owns the
    # arguments, and the locals are kept alive to the end.
    t, imu, att, att_fresh, z, z_fresh, grav, landed = borrowed(
        (t, imu, att, att_fresh, z, z_fresh, grav, landed)
    )
    var_of_probe, n_per_var, counts = borrowed((var_of_probe, n_per_var, counts))
    prm, fprm, state, mon, outs, evb = borrowed((prm, fprm, state, mon, outs, evb))
    r_att, q_cfg, q_air_base, q_bias, p0_diag, scalars = fprm
    v_min, gap_s, min_airspeed, phase_hold_s, settle_s = (
        scalars[0],
        scalars[1],
        scalars[2],
        scalars[3],
        scalars[4],
    )
    x, P, u_prev, scal, phase, imu_var, imu_count, lift_fit = state
    o_state, o_bias, o_fused, o_innov, o_mse, o_thr, o_weight, o_noise, o_median, o_isolated, o_q = outs
    isolated, last_z, last_fresh, last_att, q_gain = mon[5], mon[7], mon[8], mon[23], mon[21]
    mon_outs = (o_fused, o_innov, o_mse, o_thr, o_weight, o_noise, o_median)
    n = t.shape[0]
    n_probes = var_of_probe.shape[0]
    cap = evb[0].shape[0]
    per_step_events = 2 * n_probes + 12
    owned = (
        _make_workspace(n_probes),
        np.zeros(n_probes, dtype=np.bool_),
        np.zeros(max(n_probes * n_probes, 4)),
        np.empty(6),
        np.empty(3),
    )
    ws, valid, scratch, uk, q_air = borrowed(owned)
    adaptive = mode == MODE_ADAPTIVE
    use_lift = adaptive and scalars[5] != 0.0
    spread_v, mism = mon[19], mon[16]
    x_lift, z_lift, r_lift = ws.lift[0], ws.lift[1], ws.lift[2]
    for k in range(n):
        if evb[7][0] + per_step_events > cap:
            keep_alive(owned)
            return k
        tk = t[k]
        for i in range(3):
            ws.given[i] = 0.0
        imu_ok = True
        for i in range(6):
            if not math.isfinite(imu[k, i]):
                imu_ok = False
        if imu_ok:
            for i in range(6):
                uk[i] = imu[k, i]
        else:
            counts[C_REJECTED_IMU] += 1
            for i in range(6):
                uk[i] = u_prev[i]
        n_valid, att_ok, air_rejected = mon_.take_air_and_attitude(
            k, tk, z, z_fresh, att, att_fresh, valid, last_fresh, last_att, last_z, counts
        )
        if not imu_ok or air_rejected:
            mon_.note_rejected(tk, scal, evb)
        if imu_ok and math.isfinite(u_prev[0]):
            mon_.imu_noise(uk, u_prev, imu_var, imu_count)
        if imu_ok and not math.isfinite(u_prev[0]):
            for i in range(6):
                u_prev[i] = uk[i]

        if scal[1] == 0.0:
            if imu_ok and _ready(last_z, last_att, var_of_probe, n_per_var):
                scal[1] = 1.0
                scal[0] = tk
                for i in range(6):
                    u_prev[i] = uk[i]
            else:
                counts[C_UNINITIALISED] += 1
                counts[C_NOT_MONITORED] += n_valid
                continue

        # Flight phase: monitored only while airborne (the source's landed state, if any, and the
        # consolidated airspeed at or above the minimum).
        v_cons = consolidated(0, last_z, var_of_probe, isolated, scratch)
        ok = not landed[k] and v_cons >= min_airspeed
        change = mon_.update_phase(tk, ok, D_LANDED if landed[k] else D_SLOW, phase, phase_hold_s, evb)
        if change == 1:
            counts[C_AIR_USED] += n_valid
            reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated, True, scratch)
            mon_.restart_windows(mon, prm, tk)
            mon_.restart_calibration(mon)
            scal[0] = tk
            for i in range(6):
                u_prev[i] = uk[i]
            _write_outputs(k, x, ws.given, isolated, q_gain, o_state, o_bias, o_isolated, o_q)
            continue
        if phase[0] != 1.0:
            counts[C_NOT_MONITORED] += n_valid
            scal[0] = tk
            for i in range(6):
                u_prev[i] = uk[i]
            continue
        counts[C_AIR_USED] += n_valid

        dt = tk - scal[0]
        if not (dt > 0.0) or dt > gap_s:
            counts[C_GAPS] += 1
            event(evb, tk, EV_DATA_GAP, -1, 0, np.nan, np.nan, 0)
            reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated, True, scratch)
            mon_.restart_windows(mon, prm, tk)
            scal[0] = tk
            for i in range(6):
                u_prev[i] = uk[i]
            _write_outputs(k, x, ws.given, isolated, q_gain, o_state, o_bias, o_isolated, o_q)
            continue

        qd = ws.qd
        for i in range(6):
            qd[i] = max(q_cfg[i], imu_var[i]) if imu_count[0] >= 50 else q_cfg[i]
        for i in range(3):
            q_air[i] = q_air_base[i] * q_gain[i]
        _predict(x, P, u_prev, uk, dt, grav[k], qd, q_air, q_bias, v_min, ws)
        xp = ws.xp
        for i in range(NX):
            xp[i] = x[i]

        # The shared monitor judges every variable against the prediction (eqs. 27-30) ...
        pred, pvar, res, K, AP = ws.pred, ws.pvar, ws.res, ws.K, ws.AP
        for v in range(3):
            pred[v] = xp[v]
            pvar[v] = P[v, v]
        # Judged once settled, and not while the phase is ending (landing: the condition is off).
        decide = mon_.settled(tk, phase, settle_s) and ok
        z_k = z[k]
        mon_.monitor_variables(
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
            COAST_LIFT if use_lift and lift_.ready(lift_fit[0], tk) else 0,
            scratch,
            res,
        )

        # ... and the model takes the consolidated measurements (eqs. 23-25), and alpha and beta
        # from the accelerometers through the identified lift and side-force relations, at the
        # vanes' rate.
        for a in range(2):
            v = a + 1
            x_lift[a], z_lift[a], r_lift[a] = np.nan, np.nan, np.nan
            if use_lift and n_per_var[v] > 0 and res[2, v] == 0.0 and math.isfinite(res[5, v]):
                sign = lift_.LOAD_SIGN[a]
                x_lift[a] = lift_.regressor(sign * uk[3 - v], sign * xp[8 - v], xp[0], grav[k], v_min)
                if not mism[v]:
                    z_lift[a], r_lift[a] = lift_.predict(lift_fit[a], tk, x_lift[a])
        # The lift's witness of the model's airspeed (for the common-mode test), where the vanes
        # agree well enough to teach the fit.
        wit = ws.wit
        for v in range(3):
            wit[0, v] = np.nan
            wit[1, v] = xp[v]
        r_speed = np.nan
        if (
            math.isfinite(x_lift[0])
            and _healthy_read(1, var_of_probe, valid, isolated) >= 2
            and spread_v[1] < mon_.CALM_DISAGREE
            and not mism[1]
            and math.isfinite(res[3, 1])
        ):
            wit[0, 0], r_speed = lift_.speed_error(lift_fit[0], tk, x_lift[0], res[3, 1], xp[0], v_min)
        for v in range(3):
            if res[2, v] != 0.0:
                restart_variable(x, P, v, res[3, v], p0_diag)
            elif math.isfinite(res[0, v]):
                # Disagreeing probes: their mean is only as good as their spread.
                r_v = res[1, v] + res[4, v]
                # x[v] may already hold earlier scalar updates: the innovation is against it.
                scalar_update(x, P, v, xp[v] + res[0, v] - x[v], r_v, K, AP)
                ws.given[v] = given_shift(pvar[v], res, v)
        for a in range(2):
            v = a + 1
            if math.isfinite(z_lift[a]):
                scalar_update(x, P, v, z_lift[a] - x[v], r_lift[a], K, AP)
            if (
                math.isfinite(x_lift[a])
                and _healthy_read(v, var_of_probe, valid, isolated) >= 2
                and spread_v[v] < mon_.CALM_DISAGREE
                and not mism[v]
                and math.isfinite(res[3, v])
                and not mon[15][0]  # the regressors take the airspeed: a measured one
                and not (a == 0 and adaptive and mon_.witness_suspects(mon, 0))
            ):
                lift_.learn(lift_fit[a], tk, x_lift[a], res[3, v], lift_.SLOPE_SIGN[a])
        if math.isfinite(wit[0, 0]) and (mon[15][0] or mon_.held_out(mon, 0)):
            # No pitot healthy (or held out on the lift's word): the lift's airspeed is the airspeed.
            scalar_update(x, P, 0, xp[0] - wit[0, 0] - x[0], r_speed, K, AP)
        if att_ok:
            scalar_update(x, P, 3, _wrap(att[k, 0] - x[3]), r_att[0], K, AP)
            scalar_update(x, P, 4, att[k, 1] - x[4], r_att[1], K, AP)
        x[3] = _wrap(x[3])
        if adaptive:
            # What the updates changed beyond the IMU's prediction: for the common-mode test, and
            # (with any restart) summed, the model less them is the IMU's own prediction, which
            # settles a dispute of every probe (see the monitor's HELD_BUCKETS).
            corr = ws.corr
            for v in range(3):
                corr[v] = x[v] - xp[v]
            if decide:
                isolated_now = mon_.common_mode(
                    k, tk, corr, wit, var_of_probe, n_per_var, prm, mon, z_k, valid, mon_outs, evb, scratch
                )
                for v in range(3):
                    if isolated_now & (1 << v):
                        ws.given[v] = 0.0  # its probes are out: the value given is not theirs
                if isolated_now & 1:
                    # The pitots isolated as common mode: the airspeed restarts at the lift's.
                    error = mon_.witness_last(mon, 0)
                    if math.isfinite(error):
                        restart_variable(x, P, 0, x[0] - error, p0_diag)
                        corr[0] = x[0] - xp[0]
            mon_.note_corrections(mon, corr)

        # The full Cholesky test every few steps (counted in the state, so that a run in chunks
        # tests the same steps): the Joseph form keeps P positive definite, and a divergence shows
        # first on the diagonal and the 2x2 minors, checked at every step.
        scal[3] += 1.0
        full_test = scal[3] >= CHOLESKY_EVERY
        if full_test:
            scal[3] = 0.0
        healthy = _looks_spd(P) and (not full_test or _is_spd(P, ws.L))
        for i in range(NX):
            if not math.isfinite(x[i]):
                healthy = False
        if not healthy:
            counts[C_RESETS] += 1
            event(evb, tk, EV_FILTER_RESET, -1, 0, np.nan, np.nan, 0)
            reinitialise(x, P, p0_diag, last_z, last_att, var_of_probe, isolated, False, scratch)
            mon_.restart_held(mon)  # the prediction jumped by what no correction carried
            for i in range(3):
                ws.given[i] = 0.0
        scal[0] = tk
        for i in range(6):
            u_prev[i] = uk[i]
        _write_outputs(k, x, ws.given, isolated, q_gain, o_state, o_bias, o_isolated, o_q)
    keep_alive(owned)
    return n


@njit(cache=True, error_model="numpy")
def given_shift(pvar, res, v):
    """What the crew is given for variable ``v`` less the five-state model's updated state: the given
    value's measurement (``res[5, v]``, each probe weighed by its own noise) less the model's
    (``res[0, v]``), through the scalar gain of the prediction's variance ``pvar`` against the model's
    measurement variance ``res[1, v]`` and spread ``res[4, v]`` (the update's gain but for the
    updates before it in the step; the other states are left as the model has them).

    In still air the prediction outweighs the probes and the shift is small; in turbulence the
    model follows the probes and the given value is their noise-weighted mean, which a gust
    (common to every probe) does not bias.
    """
    gain = pvar / (pvar + res[1, v] + res[4, v])
    return gain * (res[5, v] - res[0, v])


@njit(cache=True, error_model="numpy")
def _write_outputs(k, x, given, isolated, q_gain, o_state, o_bias, o_isolated, o_q):
    for i in range(3):
        o_state[k, i] = x[i] + given[i]
    for i in range(3, 5):
        o_state[k, i] = x[i]
    for i in range(6):
        o_bias[k, i] = x[5 + i]
    for i in range(3):
        o_q[k, i] = q_gain[i]
    for j in range(isolated.shape[0]):
        o_isolated[k, j] = isolated[j]
