"""The readable reference: the same FDI as the compiled kernel, written as plain numpy matrix algebra.

Like filterpy's kalman module, the filter mathematics are plain functions (:func:`predict`,
:func:`update`) beside a class that holds the state (:class:`ReferenceEngine`). ``Phi`` and
``Gamma`` come from one exact matrix exponential, ``expm([[F, G], [0, 0]] dt)`` (Van Loan), and the
update is the batch Joseph form. It is slow (a Python loop per step) and exists to be read and to
check the kernel: ``tests/test_kernel_vs_reference.py`` asserts agreement to 1e-9.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from . import kernel
from .config import MONITORED, EngineConfig
from .engine import COUNT_NAMES, decode_events
from .kinematics import input_matrix, state_derivative, state_jacobian, wrap_angle
from .types import Event, ProbeLayout, StepBatch, StepOutputs, empty_outputs


def discretise(F: np.ndarray, G: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi = expm(F dt)`` and ``Gamma = (int_0^dt expm(F s) ds) G`` (eqs. 19, 22).

    Parameters
    ----------
    F : ndarray, shape (n, n)
    G : ndarray, shape (n, m)
    dt : float

    Returns
    -------
    Phi : ndarray, shape (n, n)
    Gamma : ndarray, shape (n, m)
    """
    n, m = G.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = F
    block[:n, n:] = G
    e = expm(block * dt)
    return e[:n, :n], e[:n, n:]


def predict(
    x: np.ndarray,
    P: np.ndarray,
    u_prev: np.ndarray,
    u_now: np.ndarray,
    dt: float,
    g: float,
    Q: np.ndarray,
    v_min: float,
    q_air: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Time update, eqs. 17-22: RK4 with the input linear over the step; ``P = Phi P Phi' + Qd``.

    Parameters
    ----------
    x : ndarray, shape (5,)
    P : ndarray, shape (5, 5)
    u_prev, u_now : ndarray, shape (6,)
        Inputs at the start and end of the step.
    dt, g : float
        Step (s) and gravity (m/s^2).
    Q : ndarray, shape (6, 6)
        Input noise covariance.
    v_min : float
    q_air : ndarray, shape (3,), optional
        Random-walk intensity of V_TAS, alpha, beta (per second) that gusts add.

    Returns
    -------
    x_pred : ndarray, shape (5,)
    P_pred : ndarray, shape (5, 5)
    """
    u_mid = 0.5 * (u_prev + u_now)
    k1 = state_derivative(x, u_prev, g, v_min)
    k2 = state_derivative(x + 0.5 * dt * k1, u_mid, g, v_min)
    k3 = state_derivative(x + 0.5 * dt * k2, u_mid, g, v_min)
    k4 = state_derivative(x + dt * k3, u_now, g, v_min)
    x_pred = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    Phi, Gamma = discretise(state_jacobian(x, u_mid, g, v_min), input_matrix(x, v_min), dt)
    P_pred = Phi @ P @ Phi.T + Gamma @ Q @ Gamma.T
    if q_air is not None:
        P_pred[:3, :3] += np.diag(q_air) * dt
    return x_pred, 0.5 * (P_pred + P_pred.T)


def update(
    x: np.ndarray, P: np.ndarray, H: np.ndarray, innovation: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Measurement update, eqs. 23-25, Joseph form.

    Parameters
    ----------
    x : ndarray, shape (5,)
    P : ndarray, shape (5, 5)
    H : ndarray, shape (m, 5)
    innovation : ndarray, shape (m,)
        ``z - h(x)``.
    R : ndarray, shape (m, m)

    Returns
    -------
    x_post : ndarray, shape (5,)
    P_post : ndarray, shape (5, 5)
    """
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    A = np.eye(len(x)) - K @ H
    P_post = A @ P @ A.T + K @ R @ K.T
    return x + K @ innovation, 0.5 * (P_post + P_post.T)


class ReferenceEngine:
    """The adaptive (``plain=False``) or plain EKF, step by step in numpy; same interface as FdiEngine."""

    def __init__(self, layout: ProbeLayout, config: EngineConfig | None = None, plain: bool = False) -> None:
        self.layout = layout
        self.config = cfg = config or EngineConfig()
        self.name = "reference-plain-ekf" if plain else "reference-adaptive-ekf"
        self.plain = plain
        self.var = layout.variable_index
        per = [cfg.variable(MONITORED[v]) for v in self.var]
        self.R = np.array([c.sigma**2 for c in per])
        self.vcfg = per
        self.Q = np.diag([cfg.accel_sigma_m_s2**2] * 3 + [cfg.gyro_sigma_rad_s**2] * 3)
        self.P0 = np.diag(np.asarray(cfg.initial_sigma) ** 2)
        self.q_air = np.asarray(cfg.gust_sigma, dtype=float) ** 2
        self.r_att = cfg.attitude_sigma_rad**2
        n = layout.n_probes
        self.x = np.zeros(5)
        self.P = self.P0.copy()
        self.windows: list[list[float]] = [[] for _ in range(n)]
        self.isolated = np.zeros(n, dtype=bool)
        self.below_since = np.full(n, np.nan)
        self.lost = np.zeros(3, dtype=bool)
        self.last_z = np.full(n, np.nan)
        self.last_att = np.full(2, np.nan)
        self.last_fresh = np.full((n, 2), np.nan)  # last reading's time, mean interval
        self.t_prev = np.nan
        self.u_prev = np.full(6, np.nan)
        self.initialised = False
        self.t_last_reject = -np.inf
        self._counts = dict.fromkeys(COUNT_NAMES, 0)

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._counts)

    def _reinitialise(self) -> None:
        for v in range(3):
            cols = np.flatnonzero((self.var == v) & np.isfinite(self.last_z))
            ok = cols[~self.isolated[cols]]
            use = ok if len(ok) else cols
            self.x[v] = self.last_z[use].mean() if len(use) else 0.0
        self.x[3:5] = self.last_att
        self.P = self.P0.copy()

    def run(self, batch: StepBatch) -> StepOutputs:
        out = empty_outputs(batch.t, self.layout.n_probes)
        raw_events: list[tuple[float, int, int, int, float, float]] = []
        cfg = self.config
        for k in range(len(batch)):
            tk = batch.t[k]
            u = batch.imu[k] if np.all(np.isfinite(batch.imu[k])) else self.u_prev
            valid = batch.probes_fresh[k] & np.isfinite(batch.probes[k])
            att_ok = batch.attitude_fresh[k] and np.all(np.isfinite(batch.attitude[k]))
            rejected = (
                not np.all(np.isfinite(batch.imu[k]))
                or np.any(batch.probes_fresh[k] & ~valid)
                or (batch.attitude_fresh[k] and not att_ok)
            )
            if rejected and not tk - self.t_last_reject < kernel.REJECT_EVENT_SPACING_S:
                raw_events.append((tk, kernel.EV_REJECTED_INPUT, -1, 0, np.nan, np.nan))
                self.t_last_reject = tk
            self._counts["air_used"] += int(valid.sum())
            self._counts["attitude_used"] += int(att_ok)
            self.last_z[valid] = batch.probes[k, valid]
            for j in np.flatnonzero(valid):
                kernel.note_fresh.py_func(self.last_fresh, j, tk)
            if att_ok:
                self.last_att = batch.attitude[k].copy()
            if not self.initialised:
                counts = self.layout.counts
                ready = np.all(np.isfinite(self.last_att)) and all(
                    counts[v] == 0 or np.isfinite(self.last_z[self.var == v]).any() for v in range(3)
                )
                if ready:
                    self._reinitialise()
                    self.initialised = True
                    self.t_prev, self.u_prev = tk, u.copy()
                    out.state[k] = self.x
                    out.isolated[k] = self.isolated
                else:
                    self._counts["steps_before_init"] += 1
                continue
            dt = tk - self.t_prev
            if not dt > 0 or dt > cfg.gap_s:
                raw_events.append((tk, kernel.EV_DATA_GAP, -1, 0, np.nan, np.nan))
                self._counts["gaps"] += 1
                self._reinitialise()
                self.windows = [[] for _ in self.windows]
                self.below_since[:] = np.nan
                self.last_fresh[np.isfinite(self.last_fresh[:, 0]), 0] = tk
                self.t_prev, self.u_prev = tk, u.copy()
                out.state[k] = self.x
                out.isolated[k] = self.isolated
                continue
            x, P = predict(
                self.x, self.P, self.u_prev, u, dt, batch.gravity[k], self.Q, cfg.v_min_m_s, self.q_air
            )
            innov = np.full(self.layout.n_probes, np.nan)
            for j in range(self.layout.n_probes):
                v, c = self.var[j], self.vcfg[j]
                ve = P[v, v] + self.R[j]
                thr = c.threshold_absolute if c.threshold_absolute else c.threshold_multiple * ve
                out.threshold[k, j] = thr
                if valid[j]:
                    innov[j] = batch.probes[k, j] - x[v]
                    w = self.windows[j]
                    w.append(innov[j] ** 2)
                    if len(w) > c.window:
                        w.pop(0)
                mse = float(np.mean(self.windows[j])) if self.windows[j] else np.nan
                out.mse[k, j] = mse
                if not self.plain and valid[j]:
                    iso, bs, ev = kernel.next_health.py_func(
                        bool(self.isolated[j]),
                        float(self.below_since[j]),
                        mse,
                        thr,
                        len(self.windows[j]) >= c.window,
                        tk,
                        c.hysteresis,
                        c.readmit_hold_s,
                    )
                    self.isolated[j], self.below_since[j] = iso, bs
                    if ev >= 0:
                        raw_events.append((tk, ev, v, j, mse, thr))
                elif (
                    not self.plain
                    and not self.isolated[j]
                    and kernel.is_silent.py_func(self.last_fresh, j, tk, cfg.silent_after_s)
                ):
                    self.isolated[j], self.below_since[j] = True, np.nan  # silent: a dropout
                    self.windows[j] = []
                    raw_events.append((tk, kernel.EV_ISOLATED, v, j, np.nan, thr))
            out.innovation[k] = innov
            if not self.plain:
                for v in range(3):
                    if self.layout.counts[v] == 0:
                        continue
                    all_out = bool(np.all(self.isolated[self.var == v]))
                    if all_out != self.lost[v]:
                        self.lost[v] = all_out
                        kind = kernel.EV_VARIABLE_LOST if all_out else kernel.EV_VARIABLE_RESTORED
                        raw_events.append((tk, kind, v, -1, np.nan, np.nan))
            rows, innovations, variances = [], [], []
            for v in range(3):
                cols = np.flatnonzero((self.var == v) & valid)
                if self.plain:
                    for j in cols:
                        rows.append(v)
                        innovations.append(innov[j])
                        variances.append(self.R[j])
                    if len(cols):
                        out.fused[k, v] = batch.probes[k, cols].mean()
                        out.weight[k, cols] = 1.0 / len(cols)
                    continue
                cols = cols[~self.isolated[cols]]
                if not len(cols):
                    continue
                basis = np.where(np.isfinite(out.mse[k, cols]), out.mse[k, cols], P[v, v] + self.R[cols])
                w = 1.0 / np.maximum(basis, kernel.MSE_FLOOR_RATIO * self.R[cols])
                out.weight[k, cols] = w / w.sum()
                out.fused[k, v] = x[v] + np.dot(w, innov[cols]) / w.sum()  # eq. 30
                rows.append(v)
                innovations.append(out.fused[k, v] - x[v])
                variances.append(np.dot(w**2, self.R[cols]) / w.sum() ** 2)
            if att_ok:
                rows += [3, 4]
                innovations += [
                    wrap_angle(batch.attitude[k, 0] - x[3]),
                    batch.attitude[k, 1] - x[4],
                ]
                variances += [self.r_att, self.r_att]
            if rows:
                H = np.eye(5)[rows]
                x, P = update(x, P, H, np.array(innovations), np.diag(variances))
            x[3] = wrap_angle(x[3])
            if not (np.all(np.isfinite(x)) and np.all(np.linalg.eigvalsh(P) > 0)):
                raw_events.append((tk, kernel.EV_FILTER_RESET, -1, 0, np.nan, np.nan))
                self._counts["filter_resets"] += 1
                self._reinitialise()
            else:
                self.x, self.P = x, P
            self.t_prev, self.u_prev = tk, u.copy()
            out.state[k] = self.x
            out.isolated[k] = self.isolated
        if raw_events:
            ts, kinds, vs, cols, mses, thrs = zip(*raw_events)
            decoded = decode_events(self.layout, ts, kinds, vs, cols)
            out.events = [
                Event(t, kind, var, probe, mse, thr)
                for (t, kind, var, probe), mse, thr in zip(decoded, mses, thrs)
            ]
        return out
