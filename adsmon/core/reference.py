"""The readable reference: the same FDI as the compiled kernel, written as plain numpy matrix algebra.

Like filterpy's kalman module, the filter mathematics are plain functions (:func:`predict`,
:func:`update`) beside a class that holds the state (:class:`ReferenceEngine`). ``Phi`` and
``Gamma`` of the bias-augmented state come from one exact matrix exponential,
``expm([[F, G], [0, 0]] dt)`` (Van Loan), and the update is the batch Joseph form. It is slow (a
Python loop per step) and exists to be read and to check the kernel:
``tests/test_kernel_vs_reference.py`` asserts agreement to 1e-9.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from . import kernel, lift, monitor
from .config import EngineConfig
from .engine import FdiEngine, drain_events, filter_parameters, landed_steps, output_views, probe_parameters
from .kinematics import input_matrix, state_derivative, state_jacobian, wrap_angle
from .monitor import MonitorState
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
    q_air: np.ndarray,
    q_bias: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Time update, eqs. 17-22, of the state augmented with the IMU biases.

    RK4 with the bias-corrected input linear over the step; ``P = Phi P Phi' + Gamma Q Gamma'``
    with ``Phi`` and ``Gamma`` of the augmented system ``F = [[F_x, -G], [0, 0]]`` from one matrix
    exponential, plus the random walks of the air states and the biases.

    Parameters
    ----------
    x : ndarray, shape (11,)
        ``[V_TAS, alpha, beta, phi, theta, b_Ax, b_Ay, b_Az, b_p, b_q, b_r]``.
    P : ndarray, shape (11, 11)
    u_prev, u_now : ndarray, shape (6,)
        Measured inputs at the start and end of the step.
    dt, g : float
        Step (s) and gravity (m/s^2).
    Q : ndarray, shape (6, 6)
        Input noise covariance.
    v_min : float
    q_air : ndarray, shape (3,)
        Random-walk intensity of V_TAS, alpha, beta (per second).
    q_bias : ndarray, shape (6,)
        Random-walk intensity of the biases (per second).

    Returns
    -------
    x_pred : ndarray, shape (11,)
    P_pred : ndarray, shape (11, 11)
    """
    b = x[5:]
    u0, u1 = u_prev - b, u_now - b
    u_mid = 0.5 * (u0 + u1)
    xa = x[:5]
    k1 = state_derivative(xa, u0, g, v_min)
    k2 = state_derivative(xa + 0.5 * dt * k1, u_mid, g, v_min)
    k3 = state_derivative(xa + 0.5 * dt * k2, u_mid, g, v_min)
    k4 = state_derivative(xa + dt * k3, u1, g, v_min)
    x_pred = x.copy()
    x_pred[:5] = xa + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    G5 = input_matrix(xa, v_min)
    F = np.zeros((11, 11))
    F[:5, :5] = state_jacobian(xa, u_mid, g, v_min)
    F[:5, 5:] = -G5
    G = np.zeros((11, 6))
    G[:5] = G5
    Phi, Gamma = discretise(F, G, dt)
    P_pred = Phi @ P @ Phi.T + Gamma @ Q @ Gamma.T
    P_pred[:3, :3] += np.diag(q_air) * dt
    P_pred[5:, 5:] += np.diag(q_bias) * dt
    return x_pred, 0.5 * (P_pred + P_pred.T)


def update(
    x: np.ndarray, P: np.ndarray, H: np.ndarray, innovation: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Measurement update, eqs. 23-25, Joseph form.

    Parameters
    ----------
    x : ndarray, shape (n,)
    P : ndarray, shape (n, n)
    H : ndarray, shape (m, n)
    innovation : ndarray, shape (m,)
        ``z - h(x)``.
    R : ndarray, shape (m, m)

    Returns
    -------
    x_post : ndarray, shape (n,)
    P_post : ndarray, shape (n, n)
    """
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    A = np.eye(len(x)) - K @ H
    P_post = A @ P @ A.T + K @ R @ K.T
    return x + K @ innovation, 0.5 * (P_post + P_post.T)


class ReferenceEngine:
    """The adaptive (``plain=False``) or plain EKF, step by step in numpy; same interface as FdiEngine.

    The filter mathematics are this module's numpy; the probe monitor, the flight phase and the IMU
    noise estimate are the very functions the kernel calls (:mod:`adsmon.core.monitor`), so that the
    comparison checks the filter and the monitor is written once.
    """

    def __init__(self, layout: ProbeLayout, config: EngineConfig | None = None, plain: bool = False) -> None:
        self.layout = layout
        self.config = cfg = config or EngineConfig()
        self.name = "reference-plain-ekf" if plain else "reference-adaptive-ekf"
        self.plain = plain
        self.var = layout.variable_index
        self.n_per_var = np.asarray(layout.counts, dtype=np.int64)
        self.prm = probe_parameters(layout, cfg)
        r_att, q_cfg, self.q_air_base, self.q_bias, self.p0, scalars = filter_parameters(cfg)
        self.r_att = float(r_att[0])
        self.q_cfg = q_cfg
        self.v_min, self.gap_s, self.min_airspeed, self.phase_hold_s, self.settle_s, use_lift = (
            float(v) for v in scalars
        )
        self.use_lift = use_lift != 0.0 and not plain
        self.lift = lift.new_state()
        n = layout.n_probes
        self.mon = MonitorState(n, int(self.prm[1].max(initial=2)), held_some=FdiEngine.held_some)
        self.x = np.zeros(11)
        self.P = np.diag(self.p0)
        self.scal = np.array([np.nan, 0.0, -np.inf])
        self.phase = np.array([0.0, np.nan, np.nan])
        self.u_prev = np.full(6, np.nan)
        self.imu_var = np.zeros(6)
        self.imu_count = np.zeros(1, dtype=np.int64)
        self.scratch = np.zeros(max(n * n, 4))

    @property
    def counts(self) -> dict[str, int]:
        return self.mon.count_dict()

    def _reinitialise(self, keep_bias: bool) -> None:
        m = self.mon.arrays
        kernel.reinitialise(self.x, self.P, self.p0, m[7], m[23], self.var, m[5], keep_bias, self.scratch)

    def run(self, batch: StepBatch) -> StepOutputs:
        out = empty_outputs(batch.t, self.layout.n_probes)
        m, counts, evb = self.mon.arrays, self.mon.counts, self.mon.buffers
        isolated, last_z, last_fresh, last_att, q_gain = m[5], m[7], m[8], m[23], m[21]
        landed = landed_steps(batch)
        valid = np.zeros(self.layout.n_probes, dtype=bool)
        events: list[Event] = []

        def record(k: int, given_shift: np.ndarray | None = None) -> None:
            out.state[k] = self.x[:5]
            if given_shift is not None:
                out.state[k, :3] += given_shift
            out.bias[k] = self.x[5:]
            out.q_gain[k] = q_gain
            out.isolated[k] = isolated

        for k in range(len(batch)):
            if evb[7][0] > monitor.EVENT_BUFFER - 64:
                events += drain_events(self.layout, evb)
            tk = batch.t[k]
            imu_ok = bool(np.all(np.isfinite(batch.imu[k])))
            u = batch.imu[k].copy() if imu_ok else self.u_prev.copy()
            if not imu_ok:
                counts[monitor.C_REJECTED_IMU] += 1
            n_valid, att_ok, air_rejected = monitor.take_air_and_attitude(
                k,
                tk,
                batch.probes,
                batch.probes_fresh,
                batch.attitude,
                batch.attitude_fresh,
                valid,
                last_fresh,
                last_att,
                last_z,
                counts,
            )
            if not imu_ok or air_rejected:
                monitor.note_rejected(tk, self.scal, evb)
            if imu_ok and np.isfinite(self.u_prev[0]):
                monitor.imu_noise(u, self.u_prev, self.imu_var, self.imu_count)
            if imu_ok and not np.isfinite(self.u_prev[0]):
                self.u_prev = u.copy()
            if self.scal[1] == 0.0:
                if imu_ok and kernel._ready(last_z, last_att, self.var, self.n_per_var):
                    self.scal[1] = 1.0
                    self.scal[0] = tk
                    self.u_prev = u.copy()
                else:
                    counts[monitor.C_UNINITIALISED] += 1
                    counts[monitor.C_NOT_MONITORED] += n_valid
                    continue
            v_cons = kernel.consolidated(0, last_z, self.var, isolated, self.scratch)
            ok = bool(not landed[k] and v_cons >= self.min_airspeed)
            reason = monitor.D_LANDED if landed[k] else monitor.D_SLOW
            change = monitor.update_phase(tk, ok, reason, self.phase, self.phase_hold_s, evb)
            if change == 1:
                counts[monitor.C_AIR_USED] += n_valid
                self._reinitialise(True)
                monitor.restart_windows(m, self.prm, tk)
                monitor.restart_calibration(m)
                self.scal[0], self.u_prev = tk, u.copy()
                record(k)
                continue
            if self.phase[0] != 1.0:
                counts[monitor.C_NOT_MONITORED] += n_valid
                self.scal[0], self.u_prev = tk, u.copy()
                continue
            counts[monitor.C_AIR_USED] += n_valid
            dt = tk - self.scal[0]
            if not dt > 0 or dt > self.gap_s:
                counts[monitor.C_GAPS] += 1
                monitor.event(evb, tk, monitor.EV_DATA_GAP, -1, 0, np.nan, np.nan, 0)
                self._reinitialise(True)
                monitor.restart_windows(m, self.prm, tk)
                self.scal[0], self.u_prev = tk, u.copy()
                record(k)
                continue
            qd = np.where(self.imu_count[0] >= 50, np.maximum(self.q_cfg, self.imu_var), self.q_cfg)
            x, P = predict(
                self.x,
                self.P,
                self.u_prev,
                u,
                dt,
                batch.gravity[k],
                np.diag(qd),
                self.v_min,
                self.q_air_base * q_gain,
                self.q_bias,
            )
            x_prior = x.copy()
            outs = output_views(out, 0)
            decide = monitor.settled(tk, self.phase, self.settle_s) and ok
            res = np.zeros((6, 3))
            monitor.monitor_variables(
                k,
                tk,
                batch.probes[k],
                valid,
                x[:3].copy(),
                np.diag(P)[:3].copy(),
                self.var,
                self.n_per_var,
                self.prm,
                m,
                outs,
                evb,
                not self.plain,
                decide,
                kernel.COAST_LIFT if self.use_lift and lift.ready(self.lift[0], tk) else 0,
                self.scratch,
                res,
            )
            results = [
                (v, res[0, v], res[1, v], res[2, v] != 0.0, res[3, v]) for v in range(3) if self.n_per_var[v]
            ]
            H_rows, innovations, variances = [], [], []
            # Alpha and beta of the lift and side-force relations (adsmon.core.lift): one more
            # measurement of each.
            x_lift, z_lift, r_lift = [np.nan, np.nan], [np.nan, np.nan], [np.nan, np.nan]
            for a, v in ((0, 1), (1, 2)):
                if self.use_lift and self.n_per_var[v] and res[2, v] == 0.0 and np.isfinite(res[5, v]):
                    sign = lift.LOAD_SIGN[a]
                    x_lift[a] = lift.regressor(
                        sign * u[3 - v], sign * x_prior[8 - v], x_prior[0], batch.gravity[k], self.v_min
                    )
                    if not m[16][v]:
                        z_lift[a], r_lift[a] = lift.predict(self.lift[a], tk, x_lift[a])
            # The lift's witness of the model's airspeed, where the vanes agree well enough to
            # teach the fit (the common-mode test's).
            witness = np.vstack([np.full(3, np.nan), x_prior[:3]])
            read_alpha = int(np.sum((self.var == 1) & valid & ~isolated))
            if np.isfinite(x_lift[0]) and read_alpha >= 2 and m[19][1] < monitor.CALM_DISAGREE:
                if not m[16][1] and np.isfinite(res[3, 1]):
                    witness[0, 0], r_speed = lift.speed_error(
                        self.lift[0], tk, x_lift[0], res[3, 1], x_prior[0], self.v_min
                    )
            given = np.zeros(3)  # the given value less the state (kernel.given_shift)
            for v, innov, var, reinit, cons in results:
                if reinit:
                    kernel.restart_variable(x, P, v, cons, self.p0)
                elif np.isfinite(innov):
                    H_rows.append(v)
                    innovations.append(innov)
                    variances.append(var + res[4, v])
                    given[v] = kernel.given_shift(P[v, v], res, v)
            for a, v in ((0, 1), (1, 2)):
                if np.isfinite(z_lift[a]):
                    H_rows.append(v)
                    innovations.append(z_lift[a] - x[v])
                    variances.append(r_lift[a])
                read = int(np.sum((self.var == v) & valid & ~isolated))
                calm = read >= 2 and m[19][v] < monitor.CALM_DISAGREE and not m[16][v]
                calm = calm and not m[15][0]  # the regressors take the airspeed: a measured one
                if a == 0 and calm and not self.plain:
                    # What the airspeed's witness is about to confirm is not learnt.
                    calm = not monitor.witness_suspects(m, 0)
                if np.isfinite(x_lift[a]) and calm and np.isfinite(res[3, v]):
                    lift.learn(self.lift[a], tk, x_lift[a], res[3, v], lift.SLOPE_SIGN[a])
            if np.isfinite(witness[0, 0]) and (m[15][0] or monitor.held_out(m, 0)):
                # No pitot healthy (or held out on the lift's word): the lift's airspeed is the
                # airspeed.
                H_rows.append(0)
                innovations.append(x_prior[0] - witness[0, 0] - x[0])
                variances.append(r_speed)
            if att_ok:
                H_rows += [3, 4]
                innovations += [wrap_angle(batch.attitude[k, 0] - x[3]), batch.attitude[k, 1] - x[4]]
                variances += [self.r_att, self.r_att]
            if H_rows:
                x, P = update(x, P, np.eye(11)[H_rows], np.array(innovations), np.diag(variances))
            x[3] = wrap_angle(x[3])
            if not self.plain and decide:
                corrections = x[:3] - x_prior[:3]
                isolated_now = monitor.common_mode(
                    k,
                    tk,
                    corrections,
                    witness,
                    self.var,
                    self.n_per_var,
                    self.prm,
                    m,
                    batch.probes[k],
                    valid,
                    outs,
                    evb,
                    self.scratch,
                )
                for v in range(3):
                    if isolated_now & (1 << v):
                        given[v] = 0.0  # its probes are out: the value given is not theirs
                if isolated_now & 1:
                    # The pitots isolated as common mode: the airspeed restarts at the lift's.
                    error = monitor.witness_last(m, 0)
                    if np.isfinite(error):
                        kernel.restart_variable(x, P, 0, x[0] - error, self.p0)
            if not self.plain:
                # The IMU's own prediction, which settles a dispute of every probe.
                monitor.note_corrections(m, x[:3] - x_prior[:3])
            if not (np.all(np.isfinite(x)) and np.all(np.linalg.eigvalsh(P) > 0)):
                counts[monitor.C_RESETS] += 1
                monitor.event(evb, tk, monitor.EV_FILTER_RESET, -1, 0, np.nan, np.nan, 0)
                self._reinitialise(False)
                monitor.restart_held(m)  # the prediction jumped by what no correction carried
                given[:] = 0.0
            else:
                self.x, self.P = x, P
            self.scal[0], self.u_prev = tk, u.copy()
            record(k, given)
        out.events = events + drain_events(self.layout, evb)
        return out
