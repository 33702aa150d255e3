"""State-of-practice consolidation, behind the same interface as the EKF engines.

:class:`MedianVoter` takes the median (mid-value select for three probes) of the probes still in
use, and a disagreement monitor rejects a probe whose reading stays further than a threshold from
that median for longer than a confirmation time (1 s by default, as the A330's monitor). A rejected
probe comes back after agreeing for the same time. The plain 3-channel EKF is
:class:`adsmon.core.engine.PlainEkf`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import monitor
from .config import MONITORED
from .engine import COUNT_NAMES, decode_events
from .types import Event, ProbeLayout, StepBatch, StepOutputs, empty_outputs


@dataclass(frozen=True)
class VoterConfig:
    """Disagreement thresholds (SI: m/s, rad), the confirmation time (s) and how long a probe may
    stay silent before it is out (s)."""

    tas: float = 5.0
    alpha: float = math.radians(2.0)
    beta: float = math.radians(2.0)
    confirmation_s: float = 1.0
    silent_after_s: float = 1.0


@njit(cache=True)
def _record(ev_t, ev_kind, ev_var, ev_col, ev_n, t, kind, var, col):
    """Append an event; True when the buffers are full (the caller returns to have them drained)."""
    i = ev_n[0]
    ev_t[i] = t
    ev_kind[i] = kind
    ev_var[i] = var
    ev_col[i] = col
    ev_n[0] = i + 1
    return ev_n[0] >= ev_t.shape[0]


@njit(cache=True)
def _vote_steps(
    t,
    att,
    att_fresh,
    z,
    z_fresh,
    var_of_probe,
    thr,
    confirm_s,
    silent_s,
    isolated,
    since,
    last_fresh,
    last_att,
    counts,
    o_state,
    o_fused,
    o_weight,
    o_isolated,
    ev_t,
    ev_kind,
    ev_var,
    ev_col,
    ev_n,
):
    n_probes = var_of_probe.shape[0]
    buf = np.empty(n_probes)
    cols = np.empty(n_probes, dtype=np.int64)
    med = np.full(3, np.nan)
    for k in range(t.shape[0]):
        tk = t[k]
        if att_fresh[k]:
            if math.isfinite(att[k, 0]) and math.isfinite(att[k, 1]):
                last_att[0] = att[k, 0]
                last_att[1] = att[k, 1]
                counts[7] += 1
            else:
                counts[2] += 1
        for v in range(3):
            m = 0
            for j in range(n_probes):
                if var_of_probe[j] == v and z_fresh[k, j]:
                    if not math.isfinite(z[k, j]):
                        counts[1] += 1
                        continue
                    counts[6] += 1
                    monitor.note_fresh(last_fresh, j, tk)
                    if not isolated[j]:
                        buf[m] = z[k, j]
                        cols[m] = j
                        m += 1
            if m == 0:
                continue
            med[v] = monitor.median(buf, m)
            o_fused[k, v] = med[v]
            for i in range(m):
                o_weight[k, cols[i]] = 1.0 / m
            # Disagreement monitor over every fresh probe of the variable (rejected ones too).
            for j in range(n_probes):
                if var_of_probe[j] != v or not z_fresh[k, j] or not math.isfinite(z[k, j]):
                    continue
                disagrees = abs(z[k, j] - med[v]) > thr[v]
                if disagrees != isolated[j]:
                    if math.isnan(since[j]):
                        since[j] = tk
                    if tk - since[j] >= confirm_s:
                        isolated[j] = disagrees
                        since[j] = np.nan
                        kind = monitor.EV_ISOLATED if disagrees else monitor.EV_READMITTED
                        if _record(ev_t, ev_kind, ev_var, ev_col, ev_n, tk, kind, v, j):
                            return k + 1
                else:
                    since[j] = np.nan
        for j in range(n_probes):
            # A silent probe (validity lost) is out at once; back after agreeing for confirm_s.
            if not isolated[j] and monitor.is_silent(last_fresh, j, tk, silent_s):
                isolated[j] = True
                since[j] = np.nan
                if _record(ev_t, ev_kind, ev_var, ev_col, ev_n, tk, monitor.EV_ISOLATED, var_of_probe[j], j):
                    return k + 1
        for v in range(3):
            o_state[k, v] = med[v]
        o_state[k, 3] = last_att[0]
        o_state[k, 4] = last_att[1]
        for j in range(n_probes):
            o_isolated[k, j] = isolated[j]
    return t.shape[0]


class MedianVoter:
    """Baseline (a): mid-value select with a disagreement monitor and a confirmation time."""

    name = "median-voter"

    def __init__(self, layout: ProbeLayout, config: VoterConfig | None = None) -> None:
        self.layout = layout
        self.config = config or VoterConfig()
        n = layout.n_probes
        self._var = layout.variable_index
        self._thr = np.array([getattr(self.config, name) for name in MONITORED])
        self.isolated = np.zeros(n, dtype=np.bool_)
        self._since = np.full(n, np.nan)
        self._last_fresh = np.full((n, 2), np.nan)
        self._last_att = np.full(2, np.nan)
        self._counts = np.zeros(monitor.N_COUNTS, dtype=np.int64)
        cap = 4096
        self._ev = (
            np.empty(cap),
            np.empty(cap, dtype=np.int64),
            np.empty(cap, dtype=np.int64),
            np.empty(cap, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
        )

    @property
    def counts(self) -> dict[str, int]:
        return {name: int(c) for name, c in zip(COUNT_NAMES, self._counts)}

    def run(self, batch: StepBatch) -> StepOutputs:
        out = empty_outputs(batch.t, self.layout.n_probes)
        start = 0
        while start < len(batch):
            done = _vote_steps(
                batch.t[start:],
                batch.attitude[start:],
                batch.attitude_fresh[start:],
                batch.probes[start:],
                batch.probes_fresh[start:],
                self._var,
                self._thr,
                self.config.confirmation_s,
                self.config.silent_after_s,
                self.isolated,
                self._since,
                self._last_fresh,
                self._last_att,
                self._counts,
                out.state[start:],
                out.fused[start:],
                out.weight[start:],
                out.isolated[start:],
                *self._ev,
            )
            ev_t, ev_kind, ev_var, ev_col, ev_n = self._ev
            m = int(ev_n[0])
            for t, kind, var, probe in decode_events(
                self.layout, ev_t[:m], ev_kind[:m], ev_var[:m], ev_col[:m]
            ):
                out.events.append(Event(t, kind, var, probe))
            ev_n[0] = 0
            start += done
        return out
