"""The Rerun sink: the only module that imports rerun.

Entities (timeline ``t``, the source clock in seconds; angles in degrees):

- ``{var}/probe{p}``, ``{var}/fused``, ``{var}/estimate``: each probe's reading, the fused value
  (eq. 30) and the EKF estimate, for ``var`` in tas, alpha, beta;
- ``{var}/isolated/probe{p}``: red crosses on a probe's reading while it is isolated;
- ``mse/{var}/probe{p}``: the probe's innovation MSE divided by its threshold (1 = threshold),
  ``mse/{var}/threshold`` the line at 1;
- ``bars/{var}``: a bar per probe, MSE over threshold, now;
- ``events``: the text log of isolations, re-admissions, gaps, resets.

Offline, whole chunks go in with ``send_columns`` (every step). Live, the viewer is updated at most
``live_hz`` times a second with the newest step, through ``rr.log`` so that Rerun batches the rows:
the engine is never slowed, and memory stays flat (thousands of tiny ``send_columns`` chunks an
hour grow Rerun's memory and the .rrd; measured in ``benches/soak.py``). A live .rrd therefore
holds the traces at the viewer rate and every event. The layout (:func:`blueprint`) is kept apart
from the logging.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import functools
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa

# A lost viewer is said once by this sink; Rerun's own gRPC client would repeat it for seconds.
os.environ.setdefault("RUST_LOG", "warn,re_grpc_client=off,re_sdk::recording_stream=off")
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

from ..core.config import MONITORED  # noqa: E402
from ..core.types import Event, StepBatch, StepOutputs, joined  # noqa: E402
from . import RunInfo  # noqa: E402

PROBE_COLOURS = [
    (31, 119, 180),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (23, 190, 207),
]
FUSED_COLOUR = (160, 160, 160)
ESTIMATE_COLOUR = (214, 39, 40)
UNIT = {"tas": "m/s", "alpha": "deg", "beta": "deg"}
EVENT_LEVEL = {"isolated": "WARN", "variable_lost": "ERROR", "filter_reset": "WARN", "data_gap": "WARN"}


def blueprint(info: RunInfo) -> rrb.Blueprint:
    """One column per monitored variable: signals, MSE over threshold, the MSE bars; events below."""
    columns = []
    for var in info.layout.monitored:
        columns.append(
            rrb.Vertical(
                rrb.TimeSeriesView(origin=var, name=f"{var} ({UNIT[var]})"),
                rrb.TimeSeriesView(origin=f"mse/{var}", name=f"{var}: MSE / threshold"),
                rrb.BarChartView(origin=f"bars/{var}", name=f"{var}: MSE / threshold now"),
                row_shares=[3, 2, 1],
            )
        )
    calibration = [
        rrb.TimeSeriesView(origin=f"noise/{var}", name=f"{var}: estimated probe noise ({UNIT[var]})")
        for var in info.layout.monitored
    ]
    if info.model.startswith("five-state"):
        calibration += [
            rrb.TimeSeriesView(origin="bias/accel", name="IMU accelerometer bias (m/s^2)"),
            rrb.TimeSeriesView(origin="bias/gyro", name="IMU gyro bias (deg/s)"),
        ]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*columns),
            rrb.Horizontal(*calibration),
            rrb.TextLogView(origin="events", name="events"),
            row_shares=[5, 2, 1],
        ),
        collapse_panels=True,
    )


class _ArrowBatch:
    """A component batch from a ready Arrow array (what ``rr.ComponentColumn`` partitions)."""

    def __init__(self, descriptor, array: pa.Array) -> None:
        self._descriptor, self._array = descriptor, array

    def as_arrow_array(self) -> pa.Array:
        return self._array

    def component_descriptor(self):
        return self._descriptor


@functools.cache
def _bar_chart_layout():
    """``BarChart.values``' component descriptor and Arrow type, read off an example chart."""
    example = next(iter(rr.BarChart.columns(values=np.zeros(1))))
    return example.component_descriptor(), rr.BarChart(np.zeros(1)).values.as_arrow_array().type


def _snapshot_marks(t: np.ndarray, last_taken_t: float, period: float) -> np.ndarray:
    """Indexes of ``t`` (s, shape (n,)) a snapshot takes: the first sample in each ``period``-long
    interval of source time (intervals at whole multiples of ``period``) later than the interval of
    ``last_taken_t`` and of every sample before it (a time that goes back, or NaN, takes nothing)."""
    bins = np.floor(t / period)
    bins[~np.isfinite(bins)] = -np.inf
    reached = np.maximum.accumulate(np.concatenate(([np.floor(last_taken_t / period)], bins)))
    return np.flatnonzero(bins > reached[:-1])


def _bar_chart_column(rows: np.ndarray):
    """One ``BarChart.values`` per row of ``rows`` (N, bars), as a single column for send_columns.

    Rerun's Python API takes one bar chart per ``rr.log`` (a tensor does not batch), at about 2 ms
    each: the MSE bars of a 30-minute log cost more than the analysis. The column is built here in
    Rerun's own Arrow layout of a tensor (taken from an example chart), all rows at once.
    """
    rows = np.ascontiguousarray(rows, dtype=np.float64)  # the F64 member of the tensor union
    n, width = rows.shape
    descriptor, tensor = _bar_chart_layout()
    shape = pa.ListArray.from_arrays(
        pa.array(np.arange(n + 1, dtype=np.int32)),
        pa.array(np.full(n, width, dtype=np.uint64)),
        type=tensor.field("shape").type,
    )
    names = pa.nulls(n, type=tensor.field("names").type)
    union = tensor.field("buffer").type
    children, code = [], None
    for i, field in enumerate(union):
        if field.name == "F64":
            code = union.type_codes[i]
            offsets = pa.array(np.arange(0, n * width + 1, width, dtype=np.int32))
            children.append(pa.ListArray.from_arrays(offsets, pa.array(rows.ravel()), type=field.type))
        else:
            children.append(pa.array([], type=field.type))
    if code is None:
        raise RuntimeError("this Rerun's tensor layout has no F64 member")  # a Rerun the sink does not know
    buffer = pa.UnionArray.from_dense(
        pa.array(np.full(n, code, dtype=np.int8)),
        pa.array(np.arange(n, dtype=np.int32)),
        children,
        [f.name for f in union],
        list(union.type_codes),
    ).view(union)  # the same layout; Rerun's type marks its children non-nullable
    values = pa.StructArray.from_arrays([shape, names, buffer], fields=list(tensor))
    return rr.ComponentColumn(descriptor, _ArrowBatch(descriptor, values), lengths=np.ones(n, dtype=np.int32))


class RerunSink:
    """Streams a run to Rerun: into an .rrd file, a spawned viewer, a gRPC URL or a local web viewer.

    The file and the viewer are separate recording streams: the viewer is optional to the
    monitoring, and losing it (it cannot open, has no display, exits, its server goes away) is
    said once through ``on_notice`` and never stops, hangs or fails the run; the .rrd goes on.

    Parameters
    ----------
    save : path or None
        Write the recording to this .rrd.
    spawn : bool
        Start a native viewer (the ``rerun`` beside this Python, else on PATH), on 127.0.0.1.
    connect : str or None
        A viewer's gRPC URL (``rerun+http://127.0.0.1:9876/proxy``).
    serve_web : bool
        Start Rerun's web viewer, bound to ``bind`` (127.0.0.1 unless the user asks otherwise).
    web_port, grpc_port : int or None
        Ports of ``serve_web`` (the web page, the gRPC server) and of ``spawn`` (gRPC); None:
        free ports chosen by the system (said through ``on_notice`` for ``serve_web``).
    live : bool
        Rate-limit the sending (``live_hz``) instead of bulk columns per chunk.
    on_notice : callable or None
        Receives one-line notices (the web viewer's address, a lost viewer); None: stderr.
    """

    def __init__(
        self,
        save: str | Path | None = None,
        spawn: bool = False,
        connect: str | None = None,
        serve_web: bool = False,
        bind: str = "127.0.0.1",
        web_port: int | None = None,
        grpc_port: int | None = None,
        live: bool = False,
        live_hz: float = 30.0,
        bars_hz: float = 2.0,
        on_notice: Callable[[str], None] | None = None,
    ) -> None:
        self.save, self.spawn, self.connect, self.serve_web = save, spawn, connect, serve_web
        self.bind, self.web_port, self.grpc_port = bind, web_port, grpc_port
        self.live, self.live_period, self.bars_period = live, 1.0 / live_hz, 1.0 / bars_hz
        self.on_notice = on_notice or (lambda text: print(f"adsmon: {text}", file=sys.stderr, flush=True))
        self._latest: tuple[StepBatch, StepOutputs] | None = None
        self._pending: list[tuple[StepBatch, StepOutputs]] = []  # bulk: chunks not yet sent
        self._last_send = -math.inf
        self._last_slow = -math.inf
        self._last_bar_t = -math.inf
        self._last_slow_series_t = -math.inf
        self._server: subprocess.Popen | None = None  # serve-web's server: stopped at close
        self._viewer: subprocess.Popen | None = None  # a spawned viewer: left open for the user
        self.rec: rr.RecordingStream | None = None
        self.view: rr.RecordingStream | None = None
        self.viewer_lost: str | None = None
        self._lost_flag: str | None = None
        self._say_once = threading.Lock()
        self._watch_stop = threading.Event()
        self._connected = threading.Event()
        # Threads that call into Rerun's native code, joined at close: see blocked_threads().
        self._threads: list[threading.Thread] = []

    # -- streams ------------------------------------------------------------------------------------
    def start(self, info: RunInfo) -> None:
        self.info = info
        recording_id = f"adsmon-{Path(info.source).name}"
        if self.save:
            # Live into a file: fewer, larger chunks (Rerun keeps an index entry per chunk, which
            # grows memory over a long session); a viewer keeps Rerun's default 200 ms tick.
            batcher = rr.ChunkBatcherConfig(flush_tick=datetime.timedelta(seconds=2)) if self.live else None
            self.rec = rr.RecordingStream("adsmon", recording_id=recording_id, batcher_config=batcher)
            Path(self.save).parent.mkdir(parents=True, exist_ok=True)
            self.rec.set_sinks(rr.FileSink(str(self.save)), default_blueprint=blueprint(info))
        url = self._open_viewer()
        if url is not None:
            # Until the connector sets its sink, the stream buffers what is logged; setting a gRPC
            # sink blocks for seconds on a viewer that is not listening yet, so not on this thread.
            self.view = rr.RecordingStream("adsmon", recording_id=recording_id)
            self._background(self._connect_and_watch, url, blueprint(info))
        self._static_styles()

    def _streams(self) -> list:
        if self._lost_flag is not None and self.view is not None:
            self._lose(self._lost_flag)
        return [s for s in (self.rec, self.view) if s is not None]

    def _guard(self, stream, call, *args, **kwargs) -> None:
        """A call on one stream; a failure of the viewer's stream loses the viewer, not the run."""
        if stream is self.rec:
            call(*args, **kwargs)
            return
        try:
            call(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - whatever the viewer's connection raises
            self._lose(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)

    def _log(self, path: str, archetype, static: bool = False) -> None:
        for stream in self._streams():
            self._guard(stream, rr.log, path, archetype, static=static, recording=stream)

    def _set_time(self, seconds: float) -> None:
        for stream in self._streams():
            self._guard(stream, rr.set_time, "t", duration=seconds, recording=stream)

    # -- the viewer ---------------------------------------------------------------------------------
    def _open_viewer(self) -> str | None:
        """Start what was asked for; the gRPC URL to stream to, or None (said why)."""
        if self.serve_web:
            grpc_port = self.grpc_port or _free_port(self.bind)
            web_port = self.web_port or _free_port(self.bind, avoid=grpc_port)
            self._server = self._start_rerun(
                [
                    "--serve-web",
                    "--bind",
                    self.bind,
                    "--port",
                    str(grpc_port),
                    "--web-viewer-port",
                    str(web_port),
                ],
                "the web viewer",
            )
            if self._server is None:
                return self.connect
            proxy = f"rerun+http://{self.bind}:{grpc_port}/proxy"
            self.on_notice(
                f"web viewer: http://{self.bind}:{web_port}/?url={urllib.parse.quote(proxy, safe='')}"
            )
            return self.connect or proxy
        if self.spawn:
            grpc_port = self.grpc_port or _free_port("127.0.0.1")
            self._viewer = self._start_rerun(
                ["--bind", "127.0.0.1", "--port", str(grpc_port)], "the Rerun viewer"
            )
            if self._viewer is None:
                return self.connect
            return self.connect or f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        return self.connect

    def _start_rerun(self, args: list[str], what: str) -> subprocess.Popen | None:
        """Start the rerun CLI; None (said once) if it cannot be found."""
        beside = Path(sys.executable).with_name("rerun")
        executable = str(beside) if beside.exists() else shutil.which("rerun")
        if executable is None:
            self._lose(f"no 'rerun' executable beside {sys.executable} or on PATH, {what} cannot start")
            return None
        # In a session of its own: Ctrl-C in the terminal does not reach it, close() stops the
        # server and the viewer binary the wrapper starts.
        proc = subprocess.Popen(
            [executable, *args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        # Not waited for: the gRPC stream buffers until the viewer listens, and the watch thread
        # notices one that dies (no display, say) without stalling the run.
        return proc

    def _connect_and_watch(self, url: str, layout: rrb.Blueprint) -> None:
        """Background: connect the viewer's stream once it listens, then notice when it is gone."""
        parsed = urllib.parse.urlparse(url)
        host, port = parsed.hostname, parsed.port
        proc = self._server or self._viewer
        deadline = time.monotonic() + VIEWER_START_S
        while proc is not None and host is not None and port is not None and not _listening(host, port):
            if proc.poll() is not None:
                self._flag_lost(f"it exited at start (code {proc.returncode}; no display?)")
                return
            if self._watch_stop.wait(0.1):
                return  # closing or aborting: close() says what it found
            if time.monotonic() > deadline:
                self._flag_lost(f"it did not listen on {host}:{port} within {VIEWER_START_S:g} s")
                return
        view = self.view
        if view is None:
            return
        try:
            view.set_sinks(rr.GrpcSink(url), default_blueprint=layout)
        except Exception as exc:  # noqa: BLE001 - a bad URL, a viewer gone: the run goes on
            self._flag_lost(f"cannot stream to {url}: {exc}")
            return
        self._connected.set()
        refused = 0
        while not self._watch_stop.wait(WATCH_PERIOD_S):
            if proc is not None:
                if proc.poll() is not None:
                    self._flag_lost(f"it exited (code {proc.returncode})")
                    return
                continue
            if host is None or port is None:
                return
            refused = 0 if _listening(host, port) else refused + 1
            if refused >= 2:
                self._flag_lost(f"{host}:{port} refuses connections")
                return

    def _lose(self, reason: str) -> None:
        """Say once that the viewer is gone and go on without it."""
        view, self.view = self.view, None
        if view is not None:
            # Its gRPC client waits up to 5 s for a server that is gone: not on this thread.
            self._background(_quiet_disconnect, view)
        self._say(reason)

    def _background(self, target: Callable, *args) -> None:
        """Run target(*args), a call into Rerun that may block on a viewer, on a thread close() joins.

        A daemon, for a hung viewer can block it for good and the process must still end: see
        blocked_threads() for what the command line does with one still inside Rerun at the end.
        """
        thread = threading.Thread(target=target, args=args, daemon=True)
        thread.start()
        self._threads.append(thread)

    def _join_background(self) -> None:
        """Wait for the threads inside Rerun to return, at most VIEWER_JOIN_S in all."""
        end = time.monotonic() + VIEWER_JOIN_S
        for thread in self._threads:
            thread.join(max(0.0, end - time.monotonic()))

    def blocked_threads(self) -> list[str]:
        """Threads still inside Rerun's native code after close() (a viewer that hangs), by name.

        Python 3.11 ends a daemon thread that takes the GIL back during interpreter finalization
        with pthread_exit, which aborts the process when it unwinds through native frames
        ("terminate called without an active exception", CPython gh-87135). A process with one left
        must end with os._exit once its outputs are flushed.
        """
        return [t.name for t in self._threads if t.is_alive()]

    def _flag_lost(self, reason: str) -> None:
        """From the watch thread: said now; the stream is dropped by the logging thread."""
        self._lost_flag = reason
        self._say(reason)

    def _say(self, reason: str, then: str = "the run goes on without it") -> None:
        with self._say_once:
            if self.viewer_lost is not None:
                return
            self.viewer_lost = reason
        self.on_notice(f"Rerun viewer unavailable: {reason}; {then}")

    def _static_styles(self) -> None:
        lay = self.info.layout
        for var in lay.monitored:
            n = lay.counts[MONITORED.index(var)]
            for p in range(1, n + 1):
                colour = PROBE_COLOURS[(p - 1) % len(PROBE_COLOURS)]
                self._log(
                    f"{var}/probe{p}",
                    rr.SeriesLines(colors=[colour], names=[f"probe {p}"], widths=[1.0]),
                    static=True,
                )
                self._log(
                    f"{var}/isolated/probe{p}",
                    rr.SeriesPoints(
                        colors=[(255, 0, 0)],
                        markers=["cross"],
                        names=[f"probe {p} isolated"],
                        marker_sizes=[3.0],
                    ),
                    static=True,
                )
                self._log(
                    f"mse/{var}/probe{p}",
                    rr.SeriesLines(colors=[colour], names=[f"probe {p}"]),
                    static=True,
                )
            self._log(
                f"{var}/fused",
                rr.SeriesLines(colors=[FUSED_COLOUR], names=["fused"], widths=[1.0]),
                static=True,
            )
            self._log(
                f"{var}/estimate",
                rr.SeriesLines(colors=[ESTIMATE_COLOUR], names=["EKF estimate"], widths=[2.0]),
                static=True,
            )
            self._log(
                f"mse/{var}/threshold",
                rr.SeriesLines(colors=[(0, 0, 0)], names=["threshold"], widths=[2.0]),
                static=True,
            )

    def write(self, batch: StepBatch, out: StepOutputs) -> None:
        for e in out.events:
            self.event(e)
        if not len(batch):
            return
        if not self.live:
            # Only what _send draws (a later boot session may lack the velocity or landed state).
            self._pending.append((dataclasses.replace(batch, velocity=None, landed=None), out))
            if sum(len(b) for b, _ in self._pending) >= BULK_SEND_STEPS:
                self._send_pending(everything=False)
            return
        self._latest = (batch, out)
        now = time.monotonic()
        if now - self._last_send >= self.live_period:
            self._flush()
            self._last_send = now

    def _flush(self) -> None:
        """Live: the newest step of every entity, as one row each."""
        if self._latest is None:
            return
        batch, out = self._latest
        self._latest = None
        lay, k = self.info.layout, len(batch) - 1
        slow_due = time.monotonic() - self._last_slow >= self.bars_period
        self._set_time(float(batch.t[k]))
        deg = math.degrees(1.0)
        for v, var in enumerate(MONITORED):
            if not lay.counts[v]:
                continue
            scale = 1.0 if var == "tas" else deg
            self._log(f"{var}/estimate", rr.Scalars(out.state[k, v] * scale))
            # The newest reading of each probe within this chunk (air data is slower than the IMU).
            ratios = []
            for p in range(1, lay.counts[v] + 1):
                j = lay.column(var, p)
                fresh = np.flatnonzero(batch.probes_fresh[:, j])
                if len(fresh):
                    value = batch.probes[fresh[-1], j] * scale
                    self._log(f"{var}/probe{p}", rr.Scalars(value))
                    if out.isolated[fresh[-1], j]:
                        self._log(f"{var}/isolated/probe{p}", rr.Scalars(value))
                ratio = out.mse[k, j] / out.threshold[k, j]
                if math.isfinite(ratio):
                    self._log(f"mse/{var}/probe{p}", rr.Scalars(ratio))
                ratios.append(ratio)
            fused = np.flatnonzero(np.isfinite(out.fused[:, v]))
            if len(fused):
                self._log(f"{var}/fused", rr.Scalars(out.fused[fused[-1], v] * scale))
            if slow_due:  # the constant threshold line and the bars need no more than a few Hz
                self._log(f"mse/{var}/threshold", rr.Scalars(1.0))
                self._log(f"bars/{var}", rr.BarChart(np.nan_to_num(np.array(ratios), nan=0.0)))
        if slow_due:
            self._last_slow = time.monotonic()

    def _send_pending(self, everything: bool = True) -> None:
        """Bulk: the steps written since the last send, in sends of exactly ``BULK_SEND_STEPS``
        counted from the first step (so that the sends, and the .rrd, do not depend on how the
        steps came in chunks); with ``everything``, the rest too."""
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        batch, out = joined([b for b, _ in pending]), joined([o for _, o in pending])
        start = 0
        while len(batch) - start >= BULK_SEND_STEPS or (everything and start < len(batch)):
            stop = min(start + BULK_SEND_STEPS, len(batch))
            self._send(batch.slice(start, stop), out.slice(start, stop))
            start = stop
        if start < len(batch):
            self._pending = [(batch.slice(start, len(batch)), out.slice(start, len(batch)))]

    def _send(self, batch: StepBatch, out: StepOutputs) -> None:
        lay = self.info.layout
        t = batch.t
        deg = math.degrees(1.0)
        marks = _snapshot_marks(t, self._last_bar_t, self.bars_period)
        if len(marks):
            self._last_bar_t = float(t[marks[-1]])
        # The learnt noise and IMU biases move over tens of seconds: SLOW_SERIES_PERIOD_S apart.
        slow = _snapshot_marks(t, self._last_slow_series_t, SLOW_SERIES_PERIOD_S)
        if len(slow):
            self._last_slow_series_t = float(t[slow[-1]])
        t_slow = t[slow]
        for v, var in enumerate(MONITORED):
            if not lay.counts[v]:
                continue
            scale = 1.0 if var == "tas" else deg
            self._column(f"{var}/estimate", t, out.state[:, v] * scale)
            fused = np.isfinite(out.fused[:, v])
            self._column(f"{var}/fused", t[fused], out.fused[fused, v] * scale)
            ratios = []
            for p in range(1, lay.counts[v] + 1):
                j = lay.column(var, p)
                fresh = batch.probes_fresh[:, j]
                self._column(f"{var}/probe{p}", t[fresh], batch.probes[fresh, j] * scale)
                iso = fresh & out.isolated[:, j]
                if iso.any():
                    self._column(f"{var}/isolated/probe{p}", t[iso], batch.probes[iso, j] * scale)
                ratio = out.mse[:, j] / out.threshold[:, j]
                # At the probe's readings: what the monitor judges (its MSE moves only then).
                ok = np.isfinite(ratio) & fresh
                self._column(f"mse/{var}/probe{p}", t[ok], ratio[ok])
                ratios.append(ratio)
            self._column(f"mse/{var}/threshold", t[[0, -1]], np.ones(2))
            self._bars(var, t, np.stack(ratios, axis=1), marks)
            for p in range(1, lay.counts[v] + 1):
                noise = out.noise[slow, lay.column(var, p)] * scale
                ok = np.isfinite(noise)
                self._column(f"noise/{var}/probe{p}", t_slow[ok], noise[ok])
        bias = out.bias[slow]
        for i, axis in enumerate(("x", "y", "z")):
            ok = np.isfinite(bias[:, i])
            self._column(f"bias/accel/{axis}", t_slow[ok], bias[ok, i])
            ok = np.isfinite(bias[:, 3 + i])
            self._column(f"bias/gyro/{'pqr'[i]}", t_slow[ok], bias[ok, 3 + i] * deg)

    def _column(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        if len(t):
            indexes = [rr.TimeColumn("t", duration=t)]
            columns = rr.Scalars.columns(scalars=values)
            for stream in self._streams():
                self._guard(stream, rr.send_columns, path, indexes=indexes, columns=columns, recording=stream)

    def _bars(self, var: str, t: np.ndarray, ratios: np.ndarray, marks: np.ndarray) -> None:
        # A snapshot every bars_period seconds of source time (the marks of _snapshot_marks).
        if len(marks):
            rows = np.nan_to_num(ratios[marks], nan=0.0)
            indexes = [rr.TimeColumn("t", duration=t[marks])]
            columns = [_bar_chart_column(rows)]
            for stream in self._streams():
                self._guard(
                    stream, rr.send_columns, f"bars/{var}", indexes=indexes, columns=columns, recording=stream
                )

    def event(self, event: Event) -> None:
        self._set_time(float(event.t))
        who = f"{event.variable} probe {event.probe}" if event.probe else event.variable or "filter"
        text = f"{event.t:.2f} s  {event.kind}  {who}"
        if math.isfinite(event.mse) and math.isfinite(event.threshold):
            text += f"  (MSE {event.mse:.3g}, threshold {event.threshold:.3g}, SI)"
        if event.detail:
            text += f"  {event.detail}"
        self._log("events", rr.TextLog(text, level=EVENT_LEVEL.get(event.kind, "INFO")))

    def close(self, counts: dict[str, int]) -> None:
        try:
            self._send_pending()
            self._flush()
        finally:
            self._end()

    def _end(self) -> None:
        """Close's connections: the viewer reached or given up, the streams flushed, threads joined."""
        # A viewer still starting up (an offline analysis is quicker than a viewer's start): wait
        # for it to connect or to be found gone.
        end = time.monotonic() + VIEWER_START_S
        while self.view is not None and not self._connected.is_set() and self._lost_flag is None:
            if time.monotonic() > end:
                break
            self._connected.wait(0.1)
        self._watch_stop.set()
        if self._lost_flag is not None and self.view is not None:
            self._lose(self._lost_flag)
        if self.view is not None and not self._connected.is_set():
            self._lose("it was not reachable during the run")
        if self.view is not None:
            try:
                self.view.flush(timeout_sec=VIEWER_FLUSH_S if self.live else 10 * VIEWER_FLUSH_S)
            except Exception as exc:  # noqa: BLE001 - the viewer went away at the end
                self._lose(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            else:
                self._background(_quiet_disconnect, self.view)
        if self.rec is not None:
            self.rec.flush()
            self.rec.disconnect()
        self._join_background()
        if self.blocked_threads():
            # Rerun's flush can return at once to a viewer that accepted the connection and never
            # answers: the call still waiting for it is what tells.
            self._say(
                "it had not taken everything by the end of the run", "what it was sent may not have arrived"
            )
        self._stop_server()

    def abort(self) -> None:
        """The run failed: keep what the .rrd has (with the steps written and not yet sent), stop the
        web server."""
        self._watch_stop.set()
        with contextlib.suppress(Exception):
            self._send_pending()
        if self.rec is not None:
            with contextlib.suppress(Exception):
                self.rec.flush(timeout_sec=VIEWER_FLUSH_S)
        self._join_background()
        self._stop_server()

    def _stop_server(self) -> None:
        if self._server is not None and self._server.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self._server.pid, signal.SIGTERM)  # the wrapper and the viewer it started
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._server.wait(5)
        self._server = None


#: Steps a bulk .rrd sends at once, counted from the first step whatever the chunks written (held
#: until then, and at the end): every send costs a call per series whatever its length, and Rerun
#: a chunk to encode; 65536-step sends take a fifth less CPU than 16384-step ones (the engine's
#: chunks offline).
BULK_SEND_STEPS = 65536

#: Source time between two samples of the slow series (noise estimates, IMU biases) in a bulk
#: .rrd, s: a tenth of the data at a 100 Hz IMU, nothing a plot of them shows lost.
SLOW_SERIES_PERIOD_S = 0.1

#: Longest wait for a started viewer to listen, for a flush to the viewer at the end, and the
#: period of the viewer watch, s.
VIEWER_START_S = 15.0
VIEWER_FLUSH_S = 3.0
WATCH_PERIOD_S = 0.5

#: Longest wait at close for the threads inside Rerun, s: a disconnect from a viewer that is gone
#: waits Rerun's own 5 s for a last connection attempt; one from a viewer that hangs, for ever.
VIEWER_JOIN_S = 10.0


def _quiet_disconnect(stream) -> None:
    with contextlib.suppress(Exception):
        stream.disconnect()


def _listening(host: str, port: int) -> bool:
    """Something accepts TCP connections at host:port."""
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def _free_port(host: str, avoid: int | None = None) -> int:
    """A TCP port nothing listens on, chosen by the system (so that two runs never collide)."""
    while True:
        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
        if port != avoid:
            return port


#: What ``adsmon evaluate --save`` draws: per metric (key of Row.summary()), its title and format.
CAMPAIGN_METRICS = {
    "missed_detection_rate": ("missed detection rate", ".0%"),
    "delay_median_s": ("median detection delay, s", ".2f"),
    "dtp_p95": ("DTP (delay / t_max), 95th percentile", ".2f"),
    "false_alarms_per_hour": ("false alarms per flight hour", ".0f"),
    "correct_isolation_rate": ("correct isolation rate", ".0%"),
    "rms_tas_m_s": ("RMS of the tas given against truth from the fault on, m/s", ".2f"),
}
#: Width of a grid cell's bar, in characters (eighths of one drawn with partial blocks).
GRID_BAR_CELLS = 12
_BLOCKS = " \u258f\u258e\u258d\u258c\u258b\u258a\u2589"


def text_bar(value: float | None, top: float | None, cells: int = GRID_BAR_CELLS) -> str:
    """A bar of unicode blocks, ``cells`` characters long at ``top``, in eighths of a character."""
    if value is None or top is None or top <= 0:
        return ""
    eighths = round(8 * cells * min(max(value, 0.0) / top, 1.0))
    return "\u2588" * (eighths // 8) + (_BLOCKS[eighths % 8] if eighths % 8 else "")


def metric_grid(metric: str, rows: list, summaries: list[dict]) -> str:
    """One metric as a labelled grid (markdown): a row per flight and scenario, a column per method,
    each cell the value and a bar to the scale of the metric's largest value ("-": no value)."""
    title, spec = CAMPAIGN_METRICS[metric]
    methods = list(dict.fromkeys(r.method for r in rows))
    cell = {(r.flight, r.scenario, r.method): x[metric] for r, x in zip(rows, summaries)}
    values = [v for v in cell.values() if v is not None]
    top = max(values) if values else None
    lines = [
        f"### {title}",
        "",
        "| flight | scenario | " + " | ".join(methods) + " |",
        "|---|---|" + "---|" * len(methods),
    ]
    for flight, scenario in dict.fromkeys((r.flight, r.scenario) for r in rows):
        cells = []
        for method in methods:
            v = cell.get((flight, scenario, method))
            cells.append("-" if v is None else f"`{text_bar(v, top):<{GRID_BAR_CELLS}}` {format(v, spec)}")
        lines.append(f"| {flight} | {scenario} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def campaign_blueprint() -> rrb.Blueprint:
    """Tables on the left; on the right one tab per metric, a labelled scenario x method grid."""
    grids = [
        rrb.TextDocumentView(origin=f"campaign/{metric}", name=title)
        for metric, (title, _) in CAMPAIGN_METRICS.items()
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TextDocumentView(origin="campaign/summary", name="Summary"),
                rrb.TextDocumentView(origin="campaign/table", name="Every row"),
            ),
            rrb.Tabs(*grids),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def save_campaign(path: str | Path, rows: list, summary_markdown: str, table_markdown: str) -> None:
    """Write an evaluation campaign into an .rrd: the tables and a labelled grid per metric.

    Each grid names its rows (flight, scenario) and columns (method) and draws each value as a
    bar beside its number, so no lookup table is needed to tell which bar is which.
    """
    rec = rr.RecordingStream("adsmon", recording_id=f"adsmon-evaluate-{Path(path).stem}")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=campaign_blueprint())
    markdown = rr.MediaType.MARKDOWN
    rec.log("campaign/summary", rr.TextDocument(summary_markdown, media_type=markdown), static=True)
    rec.log("campaign/table", rr.TextDocument(table_markdown, media_type=markdown), static=True)
    summaries = [r.summary() for r in rows]
    for metric in CAMPAIGN_METRICS:
        rec.log(
            f"campaign/{metric}",
            rr.TextDocument(metric_grid(metric, rows, summaries), media_type=markdown),
            static=True,
        )
    rec.flush()
    rec.disconnect()


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#" + "".join(f"{c:02x}" for c in rgb)
