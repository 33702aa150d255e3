"""The paper's Fig. 3 comparison on a synthetic flight (used by ``adsmon demo``)."""

from __future__ import annotations

import numpy as np

from .core.baselines import MedianVoter
from .core.engine import FdiEngine, PlainEkf
from .core.types import ProbeLayout
from .synthetic import flight_batch, pitch_manoeuvre


def fig3_comparison(seconds: float = 60.0, seed: int = 7) -> list[str]:
    """Lines of text: per method, the isolations and the AoA error after the fault."""
    layout = ProbeLayout((3, 3, 3))
    batch, x_true = flight_batch(pitch_manoeuvre(), seconds, layout=layout, seed=seed)
    t_fault = seconds / 3
    fault = np.clip((batch.t - t_fault) * np.radians(3.0), 0, np.radians(6.0))
    for probe in (1, 2):
        batch.probes[:, layout.column("alpha", probe)] += fault
    lines = [f"double runaway on alpha probes 1 and 2 from t = {t_fault:.1f} s (up to 6 deg)"]
    late = batch.t > t_fault + 5
    for method in (FdiEngine(layout), PlainEkf(layout), MedianVoter(layout)):
        out = method.run(batch)
        iso = ", ".join(f"{e.variable}{e.probe}@{e.t:.2f}s" for e in out.events if e.kind == "isolated")
        err = np.degrees(np.abs(out.state[late, 1] - x_true[late, 1]).mean())
        lines.append(f"{method.name:>13}: isolated [{iso or 'none'}]; mean |AoA error| {err:.3f} deg")
    return lines
