"""Wires source -> (fault_injector) -> engine -> sinks: post-flight analysis, fleets, live tails.

Library functions only (no click): :func:`analyze_log`, :func:`analyze_many`, :func:`run_live`,
:func:`inspect_log`. Errors that a user caused come out as one-line exceptions
(:class:`~adsmon.sources.SourceError`, :class:`~adsmon.core.assemble.NotMonitorableError`,
:class:`~adsmon.core.config.ConfigError`, :class:`fault_injector.scenarios.ScenarioError`).
"""

from __future__ import annotations

import concurrent.futures
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from .core.assemble import Assembly, AssemblyOptions, NotMonitorableError, assemble
from .core.config import EngineConfig
from .core.models import engine_for, model_name, uses_wind_model
from .core.types import StepBatch
from .sinks import RunInfo, Sink
from .sinks.report import ReportSink
from .sources import SourceError, read_log

#: Steps per engine call offline (bounded memory for long logs).
CHUNK_STEPS = 65536
LOG_SUFFIXES = (".tlog", ".bin", ".log", ".ulg")


@dataclass(frozen=True)
class Injection:
    """``--inject``: emulate N probes from each variable's first probe and add a scenario's faults.

    ``fault_at_s`` is the onset of a built-in scenario, in seconds after the first IMU sample
    (None: a third of the log offline, 60 s live); TOML scenarios carry their own times.
    """

    scenario: str
    fault_at_s: float | None = None
    seed: int = 1
    probes: int = 3


def _injector(injection: Injection, assembly: Assembly, t0: float, duration: float):
    from fault_injector.flightlog import manifest
    from fault_injector.inject import BatchInjector
    from fault_injector.scenarios import load_scenario
    from fault_injector.triplex import TriplexConfig

    onset = t0 + (injection.fault_at_s if injection.fault_at_s is not None else duration)
    name, faults = load_scenario(injection.scenario, onset)
    injector = BatchInjector(
        assembly.layout, faults, injection.seed, TriplexConfig(n_probes=injection.probes)
    )
    return injector, manifest(injection.seed, faults, scenario=name)


def _counts(
    assembly_counts: dict, source_counts: dict, engine_counts: dict, extra: dict | None = None
) -> dict:
    """The report's counts: DESIGN's headline numbers, then every reason a sample was dropped."""
    rejected = (
        engine_counts["rejected_imu"] + engine_counts["rejected_air"] + engine_counts["rejected_attitude"]
    )
    out = {
        "imu": assembly_counts.get("imu", 0),
        "air": assembly_counts.get("air", 0),
        "attitude": assembly_counts.get("attitude", 0),
        "rejected": rejected,
        "gaps": engine_counts["gaps"],
    }
    out.update({k: v for k, v in sorted(assembly_counts.items()) if k not in out})
    out.update({f"engine_{k}": v for k, v in engine_counts.items()})
    out.update({f"source_{k}": v for k, v in sorted(source_counts.items())})
    out.update(extra or {})
    return out


def _model_note(assembly: Assembly, layout) -> str | None:
    """What the report says about the model, where it is not the paper's with vanes."""
    if uses_wind_model(layout, assembly.batch.velocity is not None):
        return (
            f"airspeed probes only: monitored against the ground velocity of {assembly.velocity_label} "
            "and a wind estimate"
        )
    if not layout.counts[1] or not layout.counts[2]:
        return "no angle-of-attack/sideslip probes: alpha and beta are not observed and coast"
    return None


def _run_info(source: str, assembly: Assembly, layout, config: EngineConfig, injected, live=False) -> RunInfo:
    has_velocity = assembly.batch.velocity is not None
    note = _model_note(assembly, layout)
    labels = assembly.probe_labels
    if injected is not None:
        labels = {
            v: [f"{ls[0]} (emulated probe {p})" for p in range(1, layout.counts[i] + 1)] if ls else []
            for i, (v, ls) in enumerate(labels.items())
        }
    return RunInfo(
        source=source,
        layout=layout,
        probe_labels=labels,
        config=config,
        imu=assembly.imu_label,
        attitude=assembly.attitude_label,
        airspeed_conversion=assembly.airspeed_conversion,
        notes=list(assembly.notes) + ([note] if note else []),
        injected=injected,
        model=model_name(layout, has_velocity),
        live=live,
    )


def analyze_log(
    path: str | Path,
    config: EngineConfig | None = None,
    options: AssemblyOptions | None = None,
    injection: Injection | None = None,
    sinks: Iterable[Sink] = (),
    report_path: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Analyse one log; returns the report (also written to ``report_path`` if given)."""
    config = config or EngineConfig()
    rec = read_log(path)
    assembly = assemble(rec, config, options)
    batch, layout = assembly.batch, assembly.layout
    injector, injected = None, None
    if injection is not None:
        duration = float(batch.t[-1] - batch.t[0]) if len(batch) else 0.0
        injector, injected = _injector(injection, assembly, float(batch.t[0]), duration / 3)
        layout = injector.layout
    engine = engine_for(layout, batch.velocity is not None, config)
    report = ReportSink(report_path)
    all_sinks = [report, *sinks]
    info = _run_info(str(path), assembly, layout, config, injected)
    for s in all_sinks:
        s.start(info)
    for start in range(0, len(batch), CHUNK_STEPS):
        chunk = batch.slice(start, min(start + CHUNK_STEPS, len(batch)))
        if injector is not None:
            chunk = injector(chunk)
        out = engine.run(chunk)
        for s in all_sinks:
            s.write(chunk, out)
        if progress is not None:
            progress(min(start + CHUNK_STEPS, len(batch)), len(batch))
    counts = _counts(assembly.counts, rec.counts, engine.counts)
    for s in all_sinks:
        s.close(counts)
    return report.report


def find_logs(paths: Iterable[str | Path]) -> list[Path]:
    """Files as given, folders expanded to the logs they hold (by suffix), sorted."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(q for q in p.iterdir() if q.suffix.lower() in LOG_SUFFIXES and q.is_file())
        else:
            out.append(p)
    return out


def _fleet_worker(args) -> tuple[str, dict | None, str | None]:
    path, config, options, injection, report_dir = args
    report_path = Path(report_dir) / f"{Path(path).stem}.report.json" if report_dir else None
    try:
        return str(path), analyze_log(path, config, options, injection, report_path=report_path), None
    except (SourceError, NotMonitorableError, ValueError) as exc:
        return str(path), None, str(exc)


def analyze_many(
    paths: Iterable[str | Path],
    config: EngineConfig | None = None,
    options: AssemblyOptions | None = None,
    injection: Injection | None = None,
    report_dir: str | Path | None = None,
    workers: int | None = None,
) -> list[tuple[str, dict | None, str | None]]:
    """Analyse logs in parallel over the cores; ``(path, report or None, error or None)`` per log.

    One bad log is reported and the rest go on.
    """
    logs = find_logs(paths)
    jobs = [(p, config, options, injection, report_dir) for p in logs]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    if workers <= 1 or len(jobs) <= 1:
        return [_fleet_worker(j) for j in jobs]
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_fleet_worker, jobs))


def run_live(
    connection: str,
    config: EngineConfig | None = None,
    options: AssemblyOptions | None = None,
    injection: Injection | None = None,
    sinks: Iterable[Sink] = (),
    report_path: str | Path | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    alert: bool = False,
    quiet_s: float = 2.0,
    discovery_s: float = 2.0,
    baud: int = 57600,
    on_status: Callable[[str], None] | None = None,
    system_id: int | None = None,
    reorder_s: float | None = None,
) -> dict:
    """Tail a live link until ``should_stop()``: the FDI at the IMU rate, results to the sinks.

    A :class:`adsmon.live.LiveSession` (see there for the phases): the vehicle is chosen by its
    HEARTBEAT (or ``system_id``), the first ``discovery_s`` seconds decide the layout and are
    replayed, samples are re-ordered within ``reorder_s`` (default: the assembly's 1 s) as
    offline; a quiet or dropped link gives a ``data_gap`` event and is re-opened. Stopped before
    monitoring began, the report says so.
    """
    from .live import LiveOptions, LiveSession

    live = LiveOptions(
        quiet_s=quiet_s,
        discovery_s=discovery_s,
        baud=baud,
        alert=alert,
        system_id=system_id,
        reorder_s=reorder_s,
    )
    session = LiveSession(connection, config, options, injection, sinks, report_path, live, on_status)
    return session.run(should_stop)


def warm_up() -> None:
    """Compile (or load from the cache) the models' kernels with a one-step run each."""
    import numpy as np

    from .core.types import ProbeLayout

    def one_step(n_probes: int) -> StepBatch:
        return StepBatch(
            np.zeros(1),
            np.zeros((1, 6)),
            np.zeros((1, 2)),
            np.zeros(1, bool),
            np.zeros((1, n_probes)),
            np.zeros((1, n_probes), bool),
            np.full(1, 9.8),
            np.zeros((1, 3)),
        )

    # Both models: which one a link needs is known only after discovery.
    engine_for(ProbeLayout((1, 1, 1)), True).run(one_step(3))
    engine_for(ProbeLayout((1, 0, 0)), True).run(one_step(1))


def inspect_log(path: str | Path) -> dict:
    """Which messages and rates a log holds, and whether adsmon can monitor it (what is missing)."""
    from .sources import detect_format

    fmt = detect_format(path)
    rec = read_log(path)
    channels = []
    for c in rec.channels:
        span = (
            float(c.t[-1] - c.t[0])
            if len(c) > 1 and math.isfinite(c.t[0]) and math.isfinite(c.t[-1])
            else 0.0
        )
        channels.append(
            {
                "kind": c.kind,
                "label": c.label,
                "samples": len(c),
                "rate_hz": (len(c) - 1) / span if span > 0 else None,
            }
        )
    out = {"source": str(path), "format": fmt, "channels": channels, "counts": rec.counts, "notes": rec.notes}
    try:
        a = assemble(rec)
        out["monitorable"] = True
        has_velocity = a.batch.velocity is not None
        out["model"] = model_name(a.layout, has_velocity)
        out["probes"] = a.probe_labels
        out["imu"] = a.imu_label
        out["airspeed_conversion"] = a.airspeed_conversion
        out["notes"] = rec.notes + a.notes
        note = _model_note(a, a.layout)
        if note:
            out["notes"].append(note)
    except NotMonitorableError as exc:
        out["monitorable"] = False
        out["missing"] = str(exc).split(": ", 1)[-1]
    return out
