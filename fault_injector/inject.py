"""Triplex emulation and faults applied to engine steps in memory (``adsmon analyze/run --inject``).

The first probe of each monitored variable becomes N probes; chunks of one stream can be passed one
after another (the emulator keeps its state).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from adsmon.core.config import MONITORED
from adsmon.core.types import ProbeLayout, StepBatch

from .faults import Corruptor, Fault
from .triplex import TriplexConfig, TriplexEmulator


class BatchInjector:
    """Turns batches of layout ``source`` into batches of N probes per monitored variable."""

    def __init__(
        self, source: ProbeLayout, faults: list[Fault], seed: int, triplex: TriplexConfig | None = None
    ):
        self.source = source
        self.triplex = triplex or TriplexConfig()
        self.faults = faults
        self.seed = seed
        self._emulator = TriplexEmulator(self.triplex, Corruptor(faults, seed), seed)
        n = self.triplex.n_probes
        self.layout = ProbeLayout(tuple(n if c else 0 for c in source.counts))

    def __call__(self, batch: StepBatch) -> StepBatch:
        """The batch with its probe columns replaced by the emulated, corrupted probes."""
        columns, fresh_cols = [], []
        for v, name in enumerate(MONITORED):
            if not self.source.counts[v]:
                continue
            col = self.source.column(name, 1)
            fresh = batch.probes_fresh[:, col]
            values, present = self._emulator.probes(name, batch.t[fresh], batch.probes[fresh, col])
            for p in range(values.shape[0]):
                c = np.full(len(batch), np.nan)
                f = np.zeros(len(batch), dtype=bool)
                c[fresh] = values[p]
                f[fresh] = present[p]
                columns.append(c)
                fresh_cols.append(f)
        # Everything but the probes as it was (the landed state, the heading, the GPS velocity).
        return dataclasses.replace(
            batch, probes=np.stack(columns, axis=1), probes_fresh=np.stack(fresh_cols, axis=1)
        )
