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

import math
from typing import Protocol

import numpy as np

from . import kernel
from .config import MONITORED, EngineConfig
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
)
_EVENT_BUFFER = 4096
#: ``detail`` of an isolation for silence (no reading for ``silent_after_s``): a dropout.
SILENT_DETAIL = "silent"


def event_buffers(capacity: int = _EVENT_BUFFER) -> tuple:
    """The kernels' event buffers: t, kind, variable, probe column, MSE, threshold, and the count."""
    return (
        np.empty(capacity),
        np.empty(capacity, dtype=np.int64),
        np.empty(capacity, dtype=np.int64),
        np.empty(capacity, dtype=np.int64),
        np.empty(capacity),
        np.empty(capacity),
        np.zeros(1, dtype=np.int64),
    )


def drain_events(layout: ProbeLayout, buffers: tuple) -> list[Event]:
    """The events a kernel wrote into ``buffers`` (which are emptied); an isolation without an MSE
    is one for silence."""
    ev_t, ev_kind, ev_var, ev_col, ev_mse, ev_thr, ev_n = buffers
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
            detail=SILENT_DETAIL if kind == "isolated" and math.isnan(ev_mse[i]) else "",
        )
        for i, (t, kind, var, probe) in enumerate(decoded)
    ]
    ev_n[0] = 0
    return events


def probe_parameters(layout: ProbeLayout, config: EngineConfig) -> tuple[np.ndarray, ...]:
    """Per probe column, in the kernels' order: R (sigma^2), window (samples), threshold multiple,
    absolute threshold (0: none), hysteresis, re-admission hold (s); each shape (n_probes,)."""
    per = [config.variable(MONITORED[v]) for v in layout.variable_index]
    return (
        np.array([c.sigma**2 for c in per]),
        np.array([c.window for c in per], dtype=np.int64),
        np.array([c.threshold_multiple for c in per]),
        np.array([c.threshold_absolute or 0.0 for c in per]),
        np.array([c.hysteresis for c in per]),
        np.array([c.readmit_hold_s for c in per]),
    )


class MonitorState:
    """What the windowed-MSE monitor keeps between calls, for either model's kernel.

    ``windows()`` gives, in the kernels' order, the MSE rings (values, position, count, running
    sum, pushes since the exact re-sum), ``isolated``, ``below_since`` and ``lost`` (per variable);
    then ``last_att``, ``last_fresh`` (per probe: last reading's time, mean interval), ``counts``
    (:data:`COUNT_NAMES`) and the event ``buffers``.
    """

    def __init__(self, n_probes: int, window_max: int) -> None:
        self.ring = np.zeros((n_probes, window_max))
        self.ring_pos = np.zeros(n_probes, dtype=np.int64)
        self.ring_cnt = np.zeros(n_probes, dtype=np.int64)
        self.ring_sum = np.zeros(n_probes)
        self.ring_pushes = np.zeros(n_probes, dtype=np.int64)
        self.isolated = np.zeros(n_probes, dtype=np.bool_)
        self.below_since = np.full(n_probes, np.nan)
        self.lost = np.zeros(3, dtype=np.bool_)
        self.last_att = np.full(2, np.nan)
        self.last_fresh = np.full((n_probes, 2), np.nan)
        self.counts = np.zeros(kernel.N_COUNTS, dtype=np.int64)
        self.buffers = event_buffers()

    def windows(self) -> tuple[np.ndarray, ...]:
        return (
            self.ring,
            self.ring_pos,
            self.ring_cnt,
            self.ring_sum,
            self.ring_pushes,
            self.isolated,
            self.below_since,
            self.lost,
        )

    def count_dict(self) -> dict[str, int]:
        """Samples used and rejected so far, by :data:`COUNT_NAMES`."""
        return {name: int(c) for name, c in zip(COUNT_NAMES, self.counts)}


def output_views(out: StepOutputs, start: int) -> tuple[np.ndarray, ...]:
    """The output rows from ``start`` on, in the kernels' order."""
    return (
        out.state[start:],
        out.fused[start:],
        out.innovation[start:],
        out.mse[start:],
        out.threshold[start:],
        out.weight[start:],
        out.isolated[start:],
    )


def run_in_chunks(batch: StepBatch, layout: ProbeLayout, monitor: MonitorState, advance) -> StepOutputs:
    """Outputs of ``batch``: ``advance(out, start)`` runs a kernel from step ``start`` and returns the
    steps it did (it stops early when the event buffers are nearly full, and they are drained)."""
    if batch.probes.shape[1] != layout.n_probes:
        raise ValueError(f"batch has {batch.probes.shape[1]} probe columns, the layout {layout.n_probes}")
    out = empty_outputs(batch.t, layout.n_probes)
    start = 0
    while start < len(batch):
        start += advance(out, start)
        out.events.extend(drain_events(layout, monitor.buffers))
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
        probe = int(numbers[ci]) if ci >= 0 and ki in (kernel.EV_ISOLATED, kernel.EV_READMITTED) else 0
        out.append((float(ti), EVENT_KINDS[ki], variable, probe))
    return out


class FdiEngine:
    """Adaptive EKF of Van Eykeren & Chu (equations 12-30) for any number of probes per variable.

    Parameters
    ----------
    layout : ProbeLayout
        Probes per variable. At least one airspeed probe is needed; alpha and beta without probes
        are not observed and coast on the kinematics.
    config : EngineConfig
    """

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
        self._r_att = np.full(2, cfg.attitude_sigma_rad**2)
        self._q_diag = np.array([cfg.accel_sigma_m_s2**2] * 3 + [cfg.gyro_sigma_rad_s**2] * 3)
        self._p0_diag = np.asarray(cfg.initial_sigma, dtype=float) ** 2
        self._q_air = np.asarray(cfg.gust_sigma, dtype=float) ** 2
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next step starts a new flight."""
        n = self.layout.n_probes
        self.x = np.zeros(5)
        self.P = np.diag(self._p0_diag)
        self._u_prev = np.full(6, np.nan)
        self._scal = np.array([np.nan, 0.0, -np.inf])
        self._monitor = MonitorState(n, int(self._probe_params[1].max(initial=2)))
        self.isolated = self._monitor.isolated
        self._last_z = np.full(n, np.nan)

    @property
    def counts(self) -> dict[str, int]:
        """Samples used and rejected so far, by :data:`COUNT_NAMES`."""
        return self._monitor.count_dict()

    def run(self, batch: StepBatch) -> StepOutputs:
        """Process the steps of ``batch`` (shape checks, then the compiled kernel)."""
        m, cfg = self._monitor, self.config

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
                self._var_of_probe,
                self._n_per_var,
                *self._probe_params,
                self._r_att,
                self._q_diag,
                self._q_air,
                self._p0_diag,
                cfg.v_min_m_s,
                cfg.gap_s,
                cfg.silent_after_s,
                self.x,
                self.P,
                self._u_prev,
                self._scal,
                *m.windows(),
                self._last_z,
                m.last_att,
                m.last_fresh,
                m.counts,
                *output_views(out, start),
                *m.buffers,
            )

        return run_in_chunks(batch, self.layout, m, advance)


class PlainEkf(FdiEngine):
    """Baseline (b), the paper's Fig. 3a: each probe a separate measurement, equal R, no isolation."""

    name = "plain-ekf"
    _mode = kernel.MODE_PLAIN
