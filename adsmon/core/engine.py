"""The FDI engine: batches of IMU steps in, estimates, MSEs, isolations and events out.

:class:`FdiEngine` is the paper's adaptive EKF (MSE-weighted fusion, isolation, re-admission).
:class:`PlainEkf` is the paper's Fig. 3a baseline: every probe a separate measurement with equal R.
Both run the compiled kernel of :mod:`adsmon.core.kernel`; the state persists between calls, so a
log can be fed in chunks and a live link one step at a time. No I/O happens here.

Example
-------
>>> engine = FdiEngine(ProbeLayout((3, 3, 3)))            # doctest: +SKIP
>>> out = engine.run(batch)                                # doctest: +SKIP
>>> [e.kind for e in out.events]                           # doctest: +SKIP
['isolated', 'isolated']
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from . import kernel, lift, monitor
from .config import MONITORED, EngineConfig
from .monitor import MonitorState
from .types import EVENT_KINDS, Event, ProbeLayout, StepBatch, StepOutputs, empty_outputs

COUNT_NAMES = (
    "rejected_imu",
    "rejected_air",
    "rejected_attitude",
    "gaps",
    "filter_resets",
    "steps_before_init",
    "air_used",
    "attitude_used",
    "air_without_ground_velocity",
    "air_not_monitored",
)
#: ``detail`` of an isolation for silence (no reading for ``silent_after_s``): a dropout.
SILENT_DETAIL = monitor.DETAILS[monitor.D_SILENT]
#: ``detail`` of an isolation of every probe of a variable for an error no motion explains.
COMMON_MODE_DETAIL = monitor.DETAILS[monitor.D_COMMON_MODE]


def drain_events(layout: ProbeLayout, buffers: tuple) -> list[Event]:
    """The events a kernel wrote into ``buffers`` (which are emptied)."""
    ev_t, ev_kind, ev_var, ev_col, ev_mse, ev_thr, ev_detail, ev_n = buffers
    m = int(ev_n[0])
    decoded = decode_events(layout, ev_t[:m], ev_kind[:m], ev_var[:m], ev_col[:m])
    events = [
        Event(
            t=t,
            kind=kind,
            variable=var,
            probe=probe,
            mse=float(ev_mse[i]),
            threshold=float(ev_thr[i]),
            detail=monitor.DETAILS[int(ev_detail[i])],
        )
        for i, (t, kind, var, probe) in enumerate(decoded)
    ]
    ev_n[0] = 0
    return events


def probe_parameters(layout: ProbeLayout, config: EngineConfig, common_mode_factor: float = 1.0) -> tuple:
    """The monitor's parameters in its order: per probe column R (sigma^2, the prior and floor),
    window (samples), threshold multiple, absolute threshold (0: none), hysteresis, re-admission hold
    (s), each shape (n_probes,); then ``silent_after_s``, ``stuck_after_s`` and the common-mode
    limit per probe column (m/s; ``common_mode_limit`` times ``common_mode_factor``, which a model
    sets to 0 when it cannot see a common error); then per probe the configured window (samples)
    and its longest duration (s; 0 for a variable's lone probe): the window in use (second) is
    fitted to each probe's rate
    (:func:`adsmon.core.monitor.restart_windows`), so every model owns its own copy."""
    per = [config.variable(MONITORED[v]) for v in layout.variable_index]
    return (
        np.array([c.sigma**2 for c in per]),
        np.array([c.window for c in per], dtype=np.int64),
        np.array([c.threshold_multiple for c in per]),
        np.array([c.threshold_absolute or 0.0 for c in per]),
        np.array([c.hysteresis for c in per]),
        np.array([c.readmit_hold_s for c in per]),
        float(config.silent_after_s),
        float(config.stuck_after_s),
        np.array([c.common_mode_limit * common_mode_factor for c in per]),
        np.array([c.window for c in per], dtype=np.int64),
        # A lone probe keeps its window in samples: no partner confirms a disagreement, its MSE
        # alone decides, and a shorter window would be noisier (a real pitot's climb-out).
        np.array([c.window_s if layout.counts[v] >= 2 else 0.0 for c, v in zip(per, layout.variable_index)]),
    )


def output_views(out: StepOutputs, start: int) -> tuple[np.ndarray, ...]:
    """The monitor's output rows from ``start`` on: fused, innovation, MSE, threshold, weight, noise,
    median."""
    return (
        out.fused[start:],
        out.innovation[start:],
        out.mse[start:],
        out.threshold[start:],
        out.weight[start:],
        out.noise[start:],
        out.median[start:],
    )


def kernel_outputs(out: StepOutputs, start: int) -> tuple[np.ndarray, ...]:
    """Every output array from ``start`` on, in the compiled models' order: state, bias, the
    monitor's rows (:func:`output_views`), isolated, process-noise gain."""
    return (
        out.state[start:],
        out.bias[start:],
        *output_views(out, start),
        out.isolated[start:],
        out.q_gain[start:],
    )


def run_in_chunks(batch: StepBatch, layout: ProbeLayout, monitor_state: MonitorState, advance) -> StepOutputs:
    """Outputs of ``batch``: ``advance(out, start)`` runs a kernel from step ``start`` and returns the
    steps it did (it stops early when the event buffers are nearly full, and they are drained)."""
    if batch.probes.shape[1] != layout.n_probes:
        raise ValueError(f"batch has {batch.probes.shape[1]} probe columns, the layout {layout.n_probes}")
    out = empty_outputs(batch.t, layout.n_probes)
    start = 0
    while start < len(batch):
        start += advance(out, start)
        out.events.extend(drain_events(layout, monitor_state.buffers))
    return out


class Method(Protocol):
    """What every FDI method offers (the adaptive EKF and the baselines)."""

    name: str
    layout: ProbeLayout

    def run(self, batch: StepBatch) -> StepOutputs:
        """Process consecutive steps; state carries over to the next call."""

    @property
    def counts(self) -> dict[str, int]:
        """Samples used and rejected so far."""


def decode_events(layout: ProbeLayout, t, kind, var, col) -> list[tuple[float, str, str, int]]:
    """Kernel event codes to ``(t, kind, variable, probe number)``."""
    out = []
    numbers = layout.probe_number
    for ti, ki, vi, ci in zip(t, kind, var, col):
        variable = MONITORED[vi] if vi >= 0 else ""
        probe = int(numbers[ci]) if ci >= 0 and ki in (monitor.EV_ISOLATED, monitor.EV_READMITTED) else 0
        out.append((float(ti), EVENT_KINDS[ki], variable, probe))
    return out


def landed_steps(batch: StepBatch) -> np.ndarray:
    """The batch's landed state per step, all False when its source has none."""
    return batch.landed if batch.landed is not None else np.zeros(len(batch), dtype=np.bool_)


class MonitoredModel:
    """What the compiled models' classes share: their monitor's state and counts (the subclass sets
    ``layout`` and ``_probe_params``, and may set ``held_confirm_s``: how long a held verdict must
    hold before it counts, s, and ``held_some``: whether its held prediction judges a dispute of
    some probes too; see :class:`~adsmon.core.monitor.MonitorState`)."""

    held_confirm_s = 0.0
    held_some = False

    def _new_monitor(self) -> None:
        self._monitor = MonitorState(
            self.layout.n_probes,
            int(self._probe_params[1].max(initial=2)),
            self.held_confirm_s,
            self.held_some,
        )
        self.isolated = self._monitor.isolated

    @property
    def counts(self) -> dict[str, int]:
        """Samples used and rejected so far, by :data:`COUNT_NAMES`."""
        return self._monitor.count_dict()


class FdiEngine(MonitoredModel):
    """Adaptive EKF of Van Eykeren & Chu (equations 12-30) for any number of probes per variable,
    with IMU-bias states, self-calibrated noise, model-mismatch handling and flight phases.

    Parameters
    ----------
    layout : ProbeLayout
        Probes per variable. At least one airspeed probe is needed; alpha and beta without probes
        are not observed and coast on the kinematics.
    config : EngineConfig
    """

    #: The IMU's own prediction judges a dispute of some of the airspeed's probes, not only of all
    #: (see the monitor's HV_SOME).
    held_some = True

    name = "adaptive-ekf"
    _mode = kernel.MODE_ADAPTIVE

    def __init__(self, layout: ProbeLayout, config: EngineConfig | None = None) -> None:
        if layout.counts[0] < 1:
            raise ValueError("the five-state model needs at least one airspeed probe")
        self.layout = layout
        self.config = config or EngineConfig()
        cfg = self.config
        self._var_of_probe = layout.variable_index
        self._n_per_var = np.asarray(layout.counts, dtype=np.int64)
        self._probe_params = probe_parameters(layout, cfg)
        self._filter_params = filter_parameters(cfg)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next step starts a new flight."""
        p0 = self._filter_params[4]
        self.x = np.zeros(kernel.NX)
        self.P = np.diag(p0)
        self._state = (
            self.x,
            self.P,
            np.full(6, np.nan),
            np.array([np.nan, 0.0, -np.inf, 0.0]),
            np.array([0.0, np.nan, np.nan]),
            np.zeros(6),
            np.zeros(1, dtype=np.int64),
            lift.new_state(),
        )
        self._new_monitor()

    @property
    def bias(self) -> np.ndarray:
        """Estimated IMU biases ``[b_Ax, b_Ay, b_Az (m/s^2), b_p, b_q, b_r (rad/s)]``, shape (6,)."""
        return self.x[5:].copy()

    def run(self, batch: StepBatch) -> StepOutputs:
        """Process the steps of ``batch`` (shape checks, then the compiled kernel)."""
        m = self._monitor
        landed = landed_steps(batch)

        def advance(out: StepOutputs, start: int) -> int:
            return kernel.run_steps(
                self._mode,
                batch.t[start:],
                batch.imu[start:],
                batch.attitude[start:],
                batch.attitude_fresh[start:],
                batch.probes[start:],
                batch.probes_fresh[start:],
                batch.gravity[start:],
                landed[start:],
                self._var_of_probe,
                self._n_per_var,
                self._probe_params,
                self._filter_params,
                self._state,
                m.arrays,
                m.counts,
                kernel_outputs(out, start),
                m.buffers,
            )

        return run_in_chunks(batch, self.layout, m, advance)


def filter_parameters(cfg: EngineConfig) -> tuple:
    """The five-state kernel's filter parameters: attitude R (2,), IMU noise Q (6,), base process
    noise of V_TAS/alpha/beta per second (3,), bias random walks per second (6,), P0 (11,), and
    ``[v_min, gap_s, min_airspeed, phase_hold_s, settle_s, lift_alpha (1.0 or 0.0)]``."""
    return (
        np.full(2, cfg.attitude_sigma_rad**2),
        np.array([cfg.accel_sigma_m_s2**2] * 3 + [cfg.gyro_sigma_rad_s**2] * 3),
        np.asarray(cfg.gust_sigma, dtype=float) ** 2,
        np.array([cfg.accel_bias_walk_m_s2**2] * 3 + [cfg.gyro_bias_walk_rad_s**2] * 3),
        np.concatenate(
            [
                np.asarray(cfg.initial_sigma, dtype=float) ** 2,
                [cfg.accel_bias_sigma_m_s2**2] * 3,
                [cfg.gyro_bias_sigma_rad_s**2] * 3,
            ]
        ),
        np.array(
            [
                cfg.v_min_m_s,
                cfg.gap_s,
                cfg.min_airspeed_m_s,
                cfg.phase_hold_s,
                cfg.settle_s,
                1.0 if cfg.lift_alpha else 0.0,
            ]
        ),
    )


class PlainEkf(FdiEngine):
    """Baseline (b), the paper's Fig. 3a: each probe a separate measurement, equal R, no isolation."""

    name = "plain-ekf"
    _mode = kernel.MODE_PLAIN
