"""The JSON report of a run (DESIGN.md format) and the per-step CSV."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..core.config import MONITORED
from ..core.types import Event, StepBatch, StepOutputs
from . import RunInfo

ANGLE = {"tas": False, "alpha": True, "beta": True}


def isolation_intervals(events: list[Event], t_end: float) -> list[dict]:
    """Per probe, each stretch from ``isolated`` to ``readmitted`` (or the end), for summaries."""
    open_at: dict[tuple[str, int], float] = {}
    out = []
    for e in events:
        key = (e.variable, e.probe)
        if e.kind == "isolated":
            open_at[key] = e.t
        elif e.kind == "readmitted" and key in open_at:
            start = open_at.pop(key)
            out.append(
                {"variable": e.variable, "probe": e.probe, "from": start, "to": e.t, "seconds": e.t - start}
            )
    for (variable, probe), start in open_at.items():
        out.append(
            {"variable": variable, "probe": probe, "from": start, "to": None, "seconds": t_end - start}
        )
    return sorted(out, key=lambda d: d["from"])


def _latest(values: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Per column, the last finite value of ``values`` (n, m), else ``previous``'s."""
    latest = np.full(values.shape[1], np.nan) if previous is None else previous.copy()
    for c in range(values.shape[1]):
        ok = np.flatnonzero(np.isfinite(values[:, c]))
        if len(ok):
            latest[c] = values[ok[-1], c]
    return latest


class ReportSink:
    """Collects events and counts; writes the JSON report at close (if a path is given)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path else None
        self.events: list[Event] = []
        self.t_first = math.nan
        self.t_last = math.nan
        self.steps = 0
        self.report: dict = {}
        self.noise_sigma: np.ndarray | None = None  # the latest estimate per probe column, SI
        self.imu_bias: np.ndarray | None = None
        #: Set by the caller before :meth:`close`: what of the log was read (the report's ``coverage``).
        self.coverage: dict | None = None

    def start(self, info: RunInfo) -> None:
        self.info = info

    def write(self, batch: StepBatch, out: StepOutputs) -> None:
        if len(batch):
            if self.t_first != self.t_first:
                self.t_first = float(batch.t[0])
            self.t_last = float(batch.t[-1])
            self.steps += len(batch)
            self.noise_sigma = _latest(out.noise, self.noise_sigma)
            self.imu_bias = _latest(out.bias, self.imu_bias)
        self.events.extend(out.events)

    def event(self, event: Event) -> None:
        self.events.append(event)

    def _estimated(self) -> dict:
        """What the engine learnt from the data: each probe's noise (m/s, deg) and the IMU biases."""
        lay = self.info.layout
        out: dict = {"noise_sigma": {}}
        for v, var in enumerate(MONITORED):
            if not lay.counts[v]:
                continue
            scale = 1.0 if var == "tas" else math.degrees(1.0)
            sig = self.noise_sigma if self.noise_sigma is not None else np.full(lay.n_probes, np.nan)
            out["noise_sigma"][var] = [
                round(float(sig[lay.column(var, p)] * scale), 6) for p in range(1, lay.counts[v] + 1)
            ]
        if self.imu_bias is not None and np.isfinite(self.imu_bias).any():
            b = self.imu_bias
            out["imu_bias"] = {
                "accel_m_s2": [round(float(x), 6) for x in b[:3]],
                "gyro_deg_s": [round(float(math.degrees(x)), 6) for x in b[3:]],
            }
        return out

    def _since_start(self, record: dict, *keys: str) -> dict:
        """Beside each time on the vehicle's clock, the seconds since the first IMU step.

        (``KEY_since_start_s``)"""
        for key in keys:
            t = record.get(key)
            record[f"{key}_since_start_s"] = (
                None if t is None or self.t_first != self.t_first else round(t - self.t_first, 6)
            )
        return record

    def close(self, counts: dict[str, int]) -> None:
        info = self.info
        cfg = info.config
        self.events.sort(key=lambda e: e.t)
        t_end = self.t_last if self.t_last == self.t_last else 0.0
        self.report = {
            "source": info.source,
            "model": info.model,
            "monitored": list(info.layout.monitored),
            "probes": {v: info.probe_labels.get(v, []) for v in MONITORED},
            "imu": info.imu,
            "attitude": info.attitude,
            "airspeed_conversion": info.airspeed_conversion,
            "notes": info.notes,
            "config": {
                "window": {v: cfg.variable(v).window for v in MONITORED},
                "threshold": {
                    v: (
                        {"absolute": cfg.variable(v).threshold_absolute}
                        if cfg.variable(v).threshold_absolute
                        else {"multiple_of_innovation_variance": cfg.variable(v).threshold_multiple}
                    )
                    for v in MONITORED
                },
                "engine": cfg.as_dict(),
            },
            "time": {"first": self.t_first, "last": self.t_last, "steps": self.steps},
            "counts": counts,
            "estimated": self._estimated(),
            "events": [self._since_start(e.as_dict(), "t") for e in self.events],
            "isolations": [
                self._since_start(i, "from", "to") for i in isolation_intervals(self.events, t_end)
            ],
        }
        if self.coverage is not None:
            self.report["coverage"] = self.coverage
        if info.injected is not None:
            self.report["injected"] = info.injected
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(self.path.suffix + ".part")
            try:
                tmp.write_text(json.dumps(_finite(self.report), indent=1) + "\n")
                os.replace(tmp, self.path)
            except BaseException:
                tmp.unlink(missing_ok=True)  # never a partial report left behind
                raise


def _finite(obj):
    """NaN/inf are not JSON: None instead."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


class CsvSink:
    """One row per step: estimates, fused values, and per probe the reading, MSE, threshold and state.

    Angles in degrees (MSE and threshold in deg^2), airspeed in m/s; column names carry the unit.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = None

    def start(self, info: RunInfo) -> None:
        self.layout = info.layout
        names = ["t_s", "tas_est_m_s", "alpha_est_deg", "beta_est_deg", "phi_est_deg", "theta_est_deg"]
        names += ["tas_fused_m_s", "alpha_fused_deg", "beta_fused_deg"]
        for j in range(info.layout.n_probes):
            v, p = info.layout.label(j)
            unit = "deg" if ANGLE[v] else "m_s"
            names += [
                f"{v}{p}_{unit}",
                f"{v}{p}_mse_{unit}2",
                f"{v}{p}_threshold_{unit}2",
                f"{v}{p}_isolated",
            ]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w")  # noqa: SIM115 - closed in close()
        self._file.write(",".join(names) + "\n")
        var = info.layout.variable_index
        self._probe_scale = np.where(var > 0, np.degrees(1.0), 1.0)

    def write(self, batch: StepBatch, out: StepOutputs) -> None:
        if not len(batch):
            return
        deg = np.degrees(1.0)
        est = out.state * np.array([1.0, deg, deg, deg, deg])
        fused = out.fused * np.array([1.0, deg, deg])
        s = self._probe_scale
        reading = np.where(batch.probes_fresh, batch.probes, np.nan) * s
        blocks = [out.t[:, None], est, fused]
        per_probe = np.stack(
            [reading, out.mse * s**2, out.threshold * s**2, out.isolated.astype(float)], axis=2
        )
        blocks.append(per_probe.reshape(len(batch), -1))
        np.savetxt(self._file, np.concatenate(blocks, axis=1), delimiter=",", fmt="%.9g")

    def event(self, event: Event) -> None:
        pass

    def close(self, counts: dict[str, int]) -> None:
        if self._file is not None:
            self._file.close()
