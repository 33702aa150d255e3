"""Wires source -> (fault_injector) -> engine -> sinks: post-flight analysis, fleets, live tails.

Library functions only (no click): :func:`analyze_log`, :func:`analyze_many`, :func:`run_live`,
:func:`inspect_log`. Errors that a user caused come out as one-line exceptions
(:class:`~adsmon.sources.SourceError`, :class:`~adsmon.core.assemble.NotMonitorableError`,
:class:`~adsmon.core.config.ConfigError`, :class:`fault_injector.scenarios.ScenarioError`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .core.assemble import Assembly, AssemblyOptions, NotMonitorableError, assemble, assemble_sessions
from .core.config import EngineConfig
from .core.engine import Method
from .core.models import airspeed_only, engine_for, model_name, uses_wind_model
from .core.recording import SETTING_KINDS, Recording
from .core.types import StepBatch, StepOutputs, joined
from .sinks import RunInfo, Sink
from .sinks.report import ReportSink
from .sources import SourceError, read_log

#: Steps per engine call offline: bounded memory for long logs, and chunks small enough that the
#: sinks writing one overlap the engine filtering the next (:func:`filtered_chunks`).
CHUNK_STEPS = 16384
#: Smallest chunk when a progress bar is shown (about 100 updates over a log).
PROGRESS_CHUNK_STEPS = 2048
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


def _injector(
    injection: Injection, assembly: Assembly, t0: float, duration: float, t_last: float | None = None
):
    """The injector and its manifest; offline (``t_last``: the log's last IMU time) the faults are
    checked against the log (a manifest must not list faults that were never applied)."""
    from fault_injector.flightlog import manifest
    from fault_injector.inject import BatchInjector
    from fault_injector.scenarios import check_fits, load_scenario
    from fault_injector.triplex import TriplexConfig

    onset = t0 + (injection.fault_at_s if injection.fault_at_s is not None else duration)
    name, faults = load_scenario(injection.scenario, onset)
    if t_last is not None:
        probes = {v: injection.probes if ls else 0 for v, ls in assembly.probe_labels.items()}
        check_fits(faults, probes, t0, t_last, name)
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
    if airspeed_only(layout):
        return (
            "airspeed probes only and no ground velocity: no model can predict them, so they are "
            "compared with each other only (a lone probe is not judged)"
        )
    if not layout.counts[1] or not layout.counts[2]:
        return "no angle-of-attack/sideslip probes: alpha and beta are not observed and coast"
    return None


def _phase_note(assembly: Assembly) -> str | None:
    """What the log says of the flight phase (None where it says nothing: the engine's defaults)."""
    parts = []
    if assembly.landed_label is not None:
        parts.append(f"landed state from {assembly.landed_label}")
    if assembly.min_airspeed_m_s is not None:
        parts.append(f"minimum airspeed {assembly.min_airspeed_m_s:g} m/s ({assembly.min_airspeed_label})")
    if not parts:
        return None
    if assembly.landed_label is None:
        parts.append("no landed state")
    if assembly.min_airspeed_m_s is None:
        parts.append("no minimum airspeed parameter (the default applies)")
    return "flight phase from the log: " + "; ".join(parts)


def _run_info(source: str, assembly: Assembly, layout, config: EngineConfig, injected, live=False) -> RunInfo:
    has_velocity = assembly.batch.velocity is not None
    note = _model_note(assembly, layout)
    phase = _phase_note(assembly)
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
        notes=list(assembly.notes) + ([note] if note else []) + ([phase] if phase else []),
        injected=injected,
        model=model_name(layout, has_velocity),
        live=live,
    )


def with_log_parameters(config: EngineConfig, assembly: Assembly) -> EngineConfig:
    """The configuration with the log's own minimum airspeed (ARSPD_FBW_MIN, FW_AIRSPD_MIN) where it
    has one and the user did not set another."""
    if assembly.min_airspeed_m_s is None or config.min_airspeed_m_s != EngineConfig().min_airspeed_m_s:
        return config
    return dataclasses.replace(config, min_airspeed_m_s=float(assembly.min_airspeed_m_s))


def filtered_chunks(
    engine: Method,
    batch: StepBatch,
    chunk_steps: int,
    injector: Callable[[StepBatch], StepBatch] | None = None,
) -> Iterator[tuple[StepBatch, StepOutputs]]:
    """``(chunk, outputs)`` of ``batch`` in order, ``chunk_steps`` at a time, the engine one chunk
    ahead in a worker thread: its compiled kernels release the GIL, so on a machine with two cores
    the sinks write one chunk while the engine filters the next (the engine's state passes from
    chunk to chunk as in a plain loop; only one chunk is ever filtering)."""

    def filtered(start: int) -> tuple[StepBatch, StepOutputs]:
        chunk = batch.slice(start, min(start + chunk_steps, len(batch)))
        if injector is not None:
            chunk = injector(chunk)
        return chunk, engine.run(chunk)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="adsmon-engine") as pool:
        ahead = None
        for start in range(0, len(batch), chunk_steps):
            current = ahead.result() if ahead is not None else filtered(start)
            nxt = start + chunk_steps
            ahead = pool.submit(filtered, nxt) if nxt < len(batch) else None
            yield current


#: Most steps filtered while the log is still read (:class:`FilterAhead`): their outputs (about
#: 0.5 kB a step) wait in memory until the whole log's assembly confirms them.
AHEAD_MAX_STEPS = 9 * CHUNK_STEPS
#: Steps at the end of a part's assembly never filtered ahead: what the rest of the log can still
#: change there (a sample held, or judged, with the ones that follow).
AHEAD_MARGIN_STEPS = 1000
#: Chunks the engine may hold filtered beyond what the sinks have taken, once the whole log is read
#: (one more waits to be handed over, and one is filtering).
AFTER_AHEAD_CHUNKS = 4
_END = object()


class FilterAhead:
    """The engine started on a log's first parts while the rest is read, in a worker thread (the
    compiled kernels release the GIL: on two cores one converts frames while the other filters).

    Each part read so far is assembled, and the engine goes on to the chunks it completes (a part
    the worker has not begun when a newer one comes is skipped; a part whose engine differs from
    the one before, a probe seen later, starts it again from there). What it filtered is used only
    where the whole log gives the same engine the same steps: the first session's probe layout,
    model and configuration equal, and every chunk filtered equal bit for bit to the whole log's
    steps there (every array of the :class:`~adsmon.core.types.StepBatch`). Then the worker goes
    straight on with the whole log's steps, while the sinks write what it filtered before.
    Otherwise it is dropped and the log filtered from the start. The engine's state after a run of
    steps depends on those steps alone, so the report is the same either way; only the time
    differs.

    Parameters
    ----------
    config, options
        Those the whole log is analysed with.
    """

    def __init__(self, config: EngineConfig, options: AssemblyOptions | None) -> None:
        self._config, self._options = config, options
        self._pool: ThreadPoolExecutor | None = None
        self._last: Future | None = None  # the newest task (the pool's one thread runs them in order)
        self._offered = 0  # parts offered; a part not yet assembled when a newer one comes is skipped
        self._stop = threading.Event()  # nothing filtered ahead can be used (or: closing)
        self._whole = threading.Event()  # the whole log is read: no more filtering of parts
        # The worker's until take (which reads them once the worker's tasks are done).
        self._key: tuple | None = None
        self._engine: Method | None = None
        self._done: list[tuple[StepBatch, StepOutputs]] = []  # whole chunks of CHUNK_STEPS
        self._rest: queue.Queue[object] = queue.Queue(maxsize=AFTER_AHEAD_CHUNKS)

    def offer(self, so_far: Recording) -> None:
        """Assemble what has been read and filter the chunks it completes, in the worker thread (a
        reader's ``on_part``: the reader goes on meanwhile)."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="adsmon-engine-ahead")
        self._offered += 1
        self._last = self._pool.submit(self._advance, so_far, self._offered)

    def _advance(self, so_far: Recording, number: int) -> None:
        if self._stop.is_set() or self._whole.is_set() or number < self._offered:
            return  # a newer part is queued: it holds this one's steps and more
        try:
            assembly = assemble(so_far, self._config, self._options)
        except Exception:  # noqa: BLE001 - a part may lack what the whole has: the whole decides
            return
        key = _engine_key(assembly, with_log_parameters(self._config, assembly))
        if key != self._key:
            # The first part, or one that changed what the engine is (a probe seen later): start
            # again from this part, nearer the whole log.
            self._key, self._engine, self._done = key, engine_for(*key), []
        steps = min(AHEAD_MAX_STEPS, (len(assembly.batch) - AHEAD_MARGIN_STEPS) // CHUNK_STEPS * CHUNK_STEPS)
        try:
            for start in range(len(self._done) * CHUNK_STEPS, steps, CHUNK_STEPS):
                if self._stop.is_set() or self._whole.is_set():
                    return
                # A copy: a view would keep this part's whole assembly alive.
                chunk = _copied(assembly.batch.slice(start, start + CHUNK_STEPS))
                self._done.append((chunk, self._engine.run(chunk)))
        except BaseException:
            self._stop.set()  # the engine may have moved on: nothing it filtered holds
            raise

    def take(
        self, assembly: Assembly, config: EngineConfig
    ) -> tuple[Method, Iterator[tuple[StepBatch, StepOutputs]]] | None:
        """The engine and the whole session's ``(chunk, outputs)``, if what was filtered holds for
        the whole log's first session ``assembly`` analysed with ``config``: what was filtered
        first (one chunk), then the rest as the worker filters it. None: filter it from the start.
        """
        if self._last is None:
            return None
        self._whole.set()  # the worker ends the chunk it is on
        try:
            self._last.result()
        except Exception:  # noqa: BLE001 - filtered again from the start: the error shows there
            self._stop.set()
        finally:
            self._last = None
        start = 0
        holds = not self._stop.is_set() and self._done and _engine_key(assembly, config) == self._key
        for chunk, _ in self._done if holds else ():
            if not _same_steps(assembly.batch.slice(start, start + len(chunk)), chunk):
                holds = False
                break
            start += len(chunk)
        done, self._done = self._done, []
        if not holds:
            self._engine = None
            return None
        self._pool.submit(self._filter_rest, assembly.batch, start)
        # One chunk for the sinks: each of their writes costs a call per series, whatever its length.
        first = [(assembly.batch.slice(0, start), joined([out for _, out in done]))]
        return self._engine, self._chunks(first)

    def _filter_rest(self, batch: StepBatch, start: int) -> None:
        try:
            for begin in range(start, len(batch), CHUNK_STEPS):
                if self._stop.is_set():
                    return
                chunk = batch.slice(begin, min(begin + CHUNK_STEPS, len(batch)))
                self._hand_over((chunk, self._engine.run(chunk)))
        except Exception as exc:  # noqa: BLE001 - raised again where the chunks are taken
            self._hand_over(exc)
            return
        self._hand_over(_END)

    def _hand_over(self, item: object) -> None:
        while not self._stop.is_set():
            try:
                self._rest.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def _chunks(self, first: list[tuple[StepBatch, StepOutputs]]) -> Iterator[tuple[StepBatch, StepOutputs]]:
        yield first.pop()  # not held here once the sinks are done with it
        while True:
            item = self._rest.get()
            if item is _END:
                return
            if isinstance(item, Exception):
                raise item
            yield item

    def close(self) -> None:
        """Stop filtering (at the next chunk) and wait for the thread."""
        self._stop.set()
        if self._pool is not None:
            self._pool.shutdown(wait=True)

    def __enter__(self) -> FilterAhead:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _engine_key(assembly: Assembly, config: EngineConfig) -> tuple:
    """What :func:`~adsmon.core.models.engine_for` makes the engine from."""
    return assembly.layout, assembly.batch.velocity is not None, config


def _copied(batch: StepBatch) -> StepBatch:
    """A batch that owns its arrays."""
    arrays = {f.name: getattr(batch, f.name) for f in dataclasses.fields(StepBatch)}
    return StepBatch(**{name: None if a is None else a.copy() for name, a in arrays.items()})


def _same_steps(whole: StepBatch, part: StepBatch) -> bool:
    """Two batches of the same steps, every array bit for bit (-0.0 is not 0.0, NaN is NaN)."""
    if len(whole) != len(part):
        return False
    for field in dataclasses.fields(StepBatch):
        a, b = getattr(whole, field.name), getattr(part, field.name)
        if a is None or b is None:
            if a is not b:
                return False
        elif a.shape != b.shape or a.dtype != b.dtype:
            return False
        elif np.ascontiguousarray(a).tobytes() != np.ascontiguousarray(b).tobytes():
            return False
    return True


def analyze_log(
    path: str | Path,
    config: EngineConfig | None = None,
    options: AssemblyOptions | None = None,
    injection: Injection | None = None,
    sinks: Iterable[Sink] = (),
    report_path: str | Path | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    filter_while_reading: bool = True,
) -> dict:
    """Analyse one log; returns the report (also written to ``report_path`` if given).

    ``progress(phase, done, total)`` is told how far each phase is: ``reading`` (bytes of the
    file), ``compiling`` (the filter's kernels, compiled on first use and cached; 0 then 1),
    ``filtering`` (engine steps). A log in which the vehicle rebooted is analysed one boot session
    at a time, each with a fresh engine on its own clock (see :class:`~adsmon.sinks.report.ReportSink`
    for the report); the other sinks follow the sessions that have the first one's probe layout.
    With ``filter_while_reading`` (and no ``injection``) the engine starts on the log's first
    parts while the rest is read, where the reader offers them (:class:`FilterAhead`: the same
    report, sooner on two cores; off where every core already has a log of its own, as in a fleet).
    """
    config = config or EngineConfig()
    ahead = FilterAhead(config, options) if filter_while_reading and injection is None else None
    with ahead if ahead is not None else contextlib.nullcontext():
        rec = read_log(
            path,
            None if progress is None else lambda done, total: progress("reading", done, total),
            on_part=None if ahead is None else ahead.offer,
        )
        found = assemble_sessions(rec, config, options)
        assemblies = [a for a in found if isinstance(a, Assembly)]
        if not assemblies:
            raise found[0]
        problem = too_little_to_monitor(assemblies[0], config)
        if problem:
            raise NotMonitorableError(f"{path}: {problem}")
        skipped = [
            f"boot session {i + 1} of {len(found)} is not monitored: {str(e).split(': ', 1)[-1]}"
            for i, e in enumerate(found)
            if isinstance(e, NotMonitorableError)
        ]
        report = ReportSink(report_path)
        sinks = list(sinks)
        total = sum(len(a.batch) for a in assemblies)
        chunk_steps = CHUNK_STEPS
        if progress is not None:
            progress("compiling", 0, 1)
            warm_up()  # a first run compiles for tens of seconds: said, not silent
            progress("compiling", 1, 1)
            chunk_steps = min(CHUNK_STEPS, max(PROGRESS_CHUNK_STEPS, total // 100))
        done = 0
        first_layout = None
        summed_assembly: dict[str, int] = {}
        summed_engine: dict[str, int] = {}
        session_counts = None
        for assembly in assemblies:
            session_config = with_log_parameters(config, assembly)
            batch, layout = assembly.batch, assembly.layout
            injector, injected = None, None
            if injection is not None:
                duration = float(batch.t[-1] - batch.t[0]) if len(batch) else 0.0
                t0, t_last = (float(batch.t[0]), float(batch.t[-1])) if len(batch) else (0.0, 0.0)
                injector, injected = _injector(injection, assembly, t0, duration / 3, t_last)
                layout = injector.layout
            # The first session may have been filtered in part while the log was read.
            taken = None
            if ahead is not None and first_layout is None:
                taken = ahead.take(assembly, session_config)
            if taken is not None:
                engine, chunks = taken
            else:
                engine = engine_for(layout, batch.velocity is not None, session_config)
                chunks = filtered_chunks(engine, batch, chunk_steps, injector)
            info = _run_info(str(path), assembly, layout, session_config, injected)
            if first_layout is None:
                first_layout = layout
                info.notes += skipped
                for s in (report, *sinks):
                    s.start(info)
                report.number_session(assembly.session + 1)
            else:
                report.begin_session(info, session_counts, assembly.session + 1)
            followers = [report, *sinks] if layout == first_layout else [report]
            for chunk, out in chunks:
                for s in followers:
                    s.write(chunk, out)
                done += len(chunk)
                if progress is not None:
                    progress("filtering", done, total)
            session_counts = {
                k: v for k, v in _counts(assembly.counts, {}, engine.counts).items() if k in HEADLINE
            }
            _add_counts(summed_assembly, assembly.counts)
            _add_counts(summed_engine, engine.counts)
        counts = _counts(summed_assembly, rec.counts, summed_engine)
        report.coverage = _coverage(rec, assemblies[0].batch, path, config.gap_s)
        report.vehicle = vehicle_identity(rec)
        report.close(counts, session_counts)
        for s in sinks:
            s.close(counts)
        return report.report


#: Parameters that hold the vehicle's MAVLink system id (ArduPilot, PX4).
SYSTEM_ID_PARAMETERS = ("SYSID_THISMAV", "MAV_SYS_ID")


def vehicle_identity(rec: Recording) -> dict:
    """Who flew the log, as far as it says: ``system_id`` (the MAVLink system whose messages were
    read; else the logged SYSID_THISMAV / MAV_SYS_ID parameter; else None) and where it came from."""
    if rec.system_id is not None:
        return {"system_id": int(rec.system_id), "system_id_from": "MAVLink messages"}
    parameters = rec.parameters
    for name in SYSTEM_ID_PARAMETERS:
        if name in parameters and math.isfinite(parameters[name]):
            return {"system_id": int(parameters[name]), "system_id_from": f"parameter {name}"}
    return {"system_id": None, "system_id_from": None}


def too_little_to_monitor(assembly: Assembly, config: EngineConfig) -> str | None:
    """Why a log, although it has an IMU and probes, holds too little to decide anything (or None).

    The IMU must step more often than ``gap_s`` (slower, every step is a data gap and a restart),
    and some probe must have a full MSE window of readings (a decision needs one).
    """
    import numpy as np

    from .core.config import MONITORED

    batch, layout = assembly.batch, assembly.layout
    n = len(batch)
    span = float(batch.t[-1] - batch.t[0]) if n > 1 else 0.0
    min_rate = 1.0 / config.gap_s
    if n < 2 or span <= 0 or (n - 1) / span < min_rate:
        rate = f"{(n - 1) / span:.2f} Hz" if span > 0 else f"{n} sample(s)"
        return f"IMU at {rate}: at least {min_rate:g} Hz needed (a step longer than gap_s is a data gap)"
    fresh = batch.probes_fresh.sum(axis=0)
    need = np.array([config.variable(MONITORED[v]).window for v in layout.variable_index])
    if not len(fresh) or not np.any(fresh >= need):
        best = int(fresh.max()) if len(fresh) else 0
        return (
            f"too short: {span:.1f} s; no probe has a full MSE window of readings (the most: {best}, "
            f"a window: {int(need.min()) if len(need) else 0}), so no decision is possible"
        )
    return None


def _coverage(rec: Recording, batch: StepBatch, path: str | Path, gap_s: float) -> dict:
    """How much of the log was read: the time the IMU steps cover (steps no longer than ``gap_s``)
    against the time the log spans (per channel, without stamps far outside its central 99 %)."""
    import numpy as np

    spans = []
    for c in rec.channels:
        t = np.asarray(c.t, dtype=float)
        t = t[np.isfinite(t)]
        if len(t) > 1:
            lo, hi = np.quantile(t, (0.005, 0.995))
            margin = 0.05 * (hi - lo)  # the true ends, without the far-off stamps of flipped bits
            t = t[(t >= lo - margin) & (t <= hi + margin)]
            spans.append((t.min(), t.max()))
    steps = np.diff(batch.t) if len(batch) > 1 else np.zeros(0)
    return {
        "log_span_s": float(max(hi for _, hi in spans) - min(lo for lo, _ in spans)) if spans else 0.0,
        "imu_covered_s": float(steps[(steps > 0) & (steps <= gap_s)].sum()),
        "imu_first_s": float(batch.t[0]) if len(batch) else None,
        "imu_last_s": float(batch.t[-1]) if len(batch) else None,
        "file_bytes": Path(path).stat().st_size,
    }


#: The report's headline counts (DESIGN.md), also given per boot session.
HEADLINE = ("imu", "air", "attitude", "rejected", "gaps")


def _add_counts(total: dict[str, int], more: dict[str, int]) -> None:
    for key, value in more.items():
        total[key] = total.get(key, 0) + value


def find_logs(paths: Iterable[str | Path]) -> list[Path]:
    """Files as given, folders expanded to the logs they hold (by suffix), sorted.

    Raises
    ------
    SourceError
        A folder holds no log (an empty table would say nothing).
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in LOG_SUFFIXES and q.is_file())
            if not found:
                raise SourceError(f"{p}: no logs in this folder ({', '.join(LOG_SUFFIXES)})")
            out += found
        else:
            out.append(p)
    return out


def _user_errors() -> tuple[type[Exception], ...]:
    from fault_injector.scenarios import ScenarioError

    from .core.config import ConfigError

    return (SourceError, NotMonitorableError, ScenarioError, ConfigError)


def analyze_many(
    paths: Iterable[str | Path],
    config: EngineConfig | None = None,
    options: AssemblyOptions | None = None,
    injection: Injection | None = None,
    report_dir: str | Path | None = None,
    workers: int | None = None,
) -> list[tuple[str, dict | None, str | None]]:
    """Analyse logs in parallel over the cores; ``(path, report or None, error or None)`` per log.

    One bad log is reported and the rest go on. :func:`adsmon.fleet.run_fleet` does the work (and
    more: a Dask cluster, the fleet database).
    """
    from .fleet import FleetSettings, run_fleet

    run = run_fleet(list(paths), config, options, injection, FleetSettings(workers=workers), report_dir)
    return [outcome.as_tuple() for outcome in run.outcomes]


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

    # Every model: which one a link or a log needs is known only after discovery.
    engine_for(ProbeLayout((1, 1, 1)), True).run(one_step(3))
    engine_for(ProbeLayout((1, 0, 0)), True).run(one_step(1))
    engine_for(ProbeLayout((2, 0, 0)), False).run(one_step(2))  # airspeed only, no GPS: the cross-check


def inspect_log(path: str | Path) -> dict:
    """Which messages and rates a log holds, and whether adsmon can monitor it (what is missing).

    Besides the channels (parameters are counted, not listed): ``not_probes`` (channel -> why it is
    not monitored), ``min_airspeed`` and ``landed_state`` (the flight phase the log gives) and
    ``sessions`` (boot sessions: more than 1 where the vehicle rebooted inside the log).
    """
    from .sources import detect_format

    fmt = detect_format(path)
    rec = read_log(path)
    channels = []
    for c in rec.channels:
        if c.kind in SETTING_KINDS:
            continue
        span = (
            float(c.t[-1] - c.t[0])
            if len(c) > 1 and math.isfinite(c.t[0]) and math.isfinite(c.t[-1])
            else 0.0
        )
        entry = {
            "kind": c.kind,
            "label": c.label,
            "samples": len(c),
            "rate_hz": (len(c) - 1) / span if span > 0 else None,
        }
        if c.session:
            entry["session"] = c.session + 1
        channels.append(entry)
    out = {
        "source": str(path),
        "format": fmt,
        "channels": channels,
        "counts": rec.counts,
        "notes": list(rec.notes),
        "parameters": len(rec.parameters),
        "sessions": rec.session_count,
    }
    try:
        a = assemble(rec)
        problem = too_little_to_monitor(a, EngineConfig())
        if problem:
            raise NotMonitorableError(f"{path}: {problem}")
        out["monitorable"] = True
        has_velocity = a.batch.velocity is not None
        out["model"] = model_name(a.layout, has_velocity)
        out["probes"] = a.probe_labels
        out["imu"] = a.imu_label
        out["airspeed_conversion"] = a.airspeed_conversion
        out["not_probes"] = a.not_probes
        out["min_airspeed"] = (
            {"m_s": a.min_airspeed_m_s, "parameter": a.min_airspeed_label}
            if a.min_airspeed_m_s is not None
            else None
        )
        out["landed_state"] = a.landed_label
        out["notes"] = rec.notes + a.notes
        for note in (_model_note(a, a.layout), _phase_note(a)):
            if note:
                out["notes"].append(note)
    except NotMonitorableError as exc:
        out["monitorable"] = False
        out["missing"] = str(exc).split(": ", 1)[-1]
    return out
