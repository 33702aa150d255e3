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


class _Session:
    """What the report keeps of one boot session."""

    def __init__(self, number: int, info: RunInfo) -> None:
        self.number = number
        self.info = info
        self.events: list[Event] = []
        self.t_first = math.nan
        self.t_last = math.nan
        self.steps = 0
        self.counts: dict[str, int] = {}
        self.noise_sigma: np.ndarray | None = None  # the latest estimate per probe column, SI
        self.imu_bias: np.ndarray | None = None

    def estimated(self) -> dict:
        """What the engine learnt from the data: each probe's noise (m/s, deg) and the IMU biases."""
        lay = self.info.layout
        out: dict = {"noise_sigma": {}}
        sig = self.noise_sigma if self.noise_sigma is not None else np.full(lay.n_probes, np.nan)
        for v, var in enumerate(MONITORED):
            if lay.counts[v]:
                scale = 1.0 if var == "tas" else math.degrees(1.0)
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

    def since_start(self, record: dict, *keys: str) -> dict:
        """Beside each time on the vehicle's clock, the seconds since the session's first IMU step
        (``KEY_since_start_s``)."""
        for key in keys:
            t = record.get(key)
            record[f"{key}_since_start_s"] = (
                None if t is None or self.t_first != self.t_first else round(t - self.t_first, 6)
            )
        return record


class ReportSink:
    """Collects events and counts; writes the JSON report at close (if a path is given).

    A log in which the vehicle rebooted is analysed one boot session at a time
    (:meth:`begin_session` between them). With one session the report is as DESIGN.md shows it.
    With several, each event and isolation carries ``"session": N`` (from 1), ``sessions`` lists
    per session its time span, steps, probes, model, headline counts and events, and ``time``
    spans from the first session's first step to the last session's last one (different clocks:
    ``time.seconds`` is the sum of the sessions' spans).
    """

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path else None
        self._sessions: list[_Session] = []
        self.report: dict = {}
        #: Set by the caller before :meth:`close`: what of the log was read (the report's ``coverage``).
        self.coverage: dict | None = None
        #: Set by the caller before :meth:`close`: who flew it (the report's ``vehicle``).
        self.vehicle: dict | None = None

    @property
    def events(self) -> list[Event]:
        """Every event so far, session after session."""
        return [e for s in self._sessions for e in s.events]

    @property
    def steps(self) -> int:
        return sum(s.steps for s in self._sessions)

    def start(self, info: RunInfo) -> None:
        self.info = info
        self._sessions = [_Session(1, info)]

    def begin_session(
        self, info: RunInfo, counts: dict[str, int] | None = None, number: int | None = None
    ) -> None:
        """The next boot session starts (``info`` its own, ``number`` its boot number from 1: the
        next one by default); ``counts`` are the headline counts of the session that ends."""
        if counts is not None:
            self._sessions[-1].counts = dict(counts)
        self._sessions.append(_Session(number or self._sessions[-1].number + 1, info))

    def number_session(self, number: int) -> None:
        """The boot number (from 1) of the current session, where earlier ones were not monitored."""
        self._sessions[-1].number = number

    def write(self, batch: StepBatch, out: StepOutputs) -> None:
        s = self._sessions[-1]
        if len(batch):
            if s.t_first != s.t_first:
                s.t_first = float(batch.t[0])
            s.t_last = float(batch.t[-1])
            s.steps += len(batch)
            s.noise_sigma = _latest(out.noise, s.noise_sigma)
            s.imu_bias = _latest(out.bias, s.imu_bias)
        s.events.extend(out.events)

    def event(self, event: Event) -> None:
        self._sessions[-1].events.append(event)

    def close(self, counts: dict[str, int], session_counts: dict[str, int] | None = None) -> None:
        """Write the report; ``session_counts`` are the last session's headline counts."""
        if session_counts is not None:
            self._sessions[-1].counts = dict(session_counts)
        if len(self._sessions) > 1:
            self._close_sessions(counts)
        else:
            self._close_one(counts)
        self._write()

    def _close_one(self, counts: dict[str, int]) -> None:
        info = self.info
        cfg = info.config
        session = self._sessions[0]
        events = sorted(session.events, key=lambda e: e.t)
        session.events = events
        t_first, t_last, steps = session.t_first, session.t_last, session.steps
        t_end = t_last if t_last == t_last else 0.0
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
            "time": {"first": t_first, "last": t_last, "steps": steps},
            "counts": counts,
            "estimated": session.estimated(),
            "events": [session.since_start(e.as_dict(), "t") for e in events],
            "isolations": [session.since_start(i, "from", "to") for i in isolation_intervals(events, t_end)],
        }
        if self.coverage is not None:
            self.report["coverage"] = self.coverage
        if self.vehicle is not None:
            self.report["vehicle"] = self.vehicle
        if info.injected is not None:
            self.report["injected"] = info.injected

    def _close_sessions(self, counts: dict[str, int]) -> None:
        self._close_one(counts)
        report = self.report
        events, isolations, sessions = [], [], []
        for s in self._sessions:
            s.events.sort(key=lambda e: e.t)
            t_end = s.t_last if s.t_last == s.t_last else 0.0
            events += [s.since_start({**e.as_dict(), "session": s.number}, "t") for e in s.events]
            mine = [
                s.since_start({**iso, "session": s.number}, "from", "to")
                for iso in isolation_intervals(s.events, t_end)
            ]
            isolations += mine
            entry = {
                "session": s.number,
                "time": {"first": s.t_first, "last": s.t_last, "steps": s.steps},
                "model": s.info.model,
                "monitored": list(s.info.layout.monitored),
                "probes": {v: s.info.probe_labels.get(v, []) for v in MONITORED},
                "counts": s.counts,
                "estimated": s.estimated(),
                "events": len(s.events),
                "isolated": len(mine),
            }
            if s.info.injected is not None:
                entry["injected"] = s.info.injected
            sessions.append(entry)
        spans = [s.t_last - s.t_first for s in self._sessions if s.steps]
        first, last = self._sessions[0], self._sessions[-1]
        report["time"] = {
            "first": first.t_first,
            "last": last.t_last,
            "steps": self.steps,
            "seconds": float(sum(spans)),
        }
        report["events"] = events
        report["isolations"] = isolations
        report["sessions"] = sessions
        report["notes"] = list(report["notes"]) + [
            f"the vehicle rebooted inside the log: {len(sessions)} boot sessions, each analysed on its own "
            "clock (events carry their session)"
        ]

    def _write(self) -> None:
        if self.path is not None:
            write_report_file(self.report, self.path)


def write_report_file(report: dict, path: str | Path) -> None:
    """Write ``report`` to ``path`` atomically (a temporary file, then a rename): never a partial
    report left behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".part")
    try:
        tmp.write_text(report_json(report))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def report_json(report: dict) -> str:
    """The report as its file holds it (NaN and inf as null, one space of indent, a final newline)."""
    return json.dumps(_finite(report), indent=1) + "\n"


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
