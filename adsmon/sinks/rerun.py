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

import datetime
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..core.config import MONITORED
from ..core.types import Event, StepBatch, StepOutputs
from . import RunInfo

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
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*columns), rrb.TextLogView(origin="events", name="events"), row_shares=[5, 1]
        ),
        collapse_panels=True,
    )


class RerunSink:
    """Streams a run to Rerun: into an .rrd file, a spawned viewer, a gRPC URL or a local web viewer.

    Parameters
    ----------
    save : path or None
        Write the recording to this .rrd.
    spawn : bool
        Start a native viewer.
    connect : str or None
        A viewer's gRPC URL (``rerun+http://127.0.0.1:9876/proxy``).
    serve_web : bool
        Start Rerun's web viewer, bound to ``bind`` (127.0.0.1 unless the user asks otherwise).
    live : bool
        Rate-limit the sending (``live_hz``) instead of bulk columns per chunk.
    """

    def __init__(
        self,
        save: str | Path | None = None,
        spawn: bool = False,
        connect: str | None = None,
        serve_web: bool = False,
        bind: str = "127.0.0.1",
        web_port: int = 9090,
        grpc_port: int = 9876,
        live: bool = False,
        live_hz: float = 30.0,
        bars_hz: float = 2.0,
    ) -> None:
        self.save, self.spawn, self.connect, self.serve_web = save, spawn, connect, serve_web
        self.bind, self.web_port, self.grpc_port = bind, web_port, grpc_port
        self.live, self.live_period, self.bars_period = live, 1.0 / live_hz, 1.0 / bars_hz
        self._latest: tuple[StepBatch, StepOutputs] | None = None
        self._last_send = -math.inf
        self._last_slow = -math.inf
        self._last_bar_t = -math.inf
        self._server: subprocess.Popen | None = None

    def start(self, info: RunInfo) -> None:
        self.info = info
        # Live into a file only: fewer, larger chunks (Rerun keeps an index entry per chunk, which
        # grows memory over a long session); a viewer keeps Rerun's default 200 ms tick.
        file_only = self.live and not (self.spawn or self.connect or self.serve_web)
        batcher = rr.ChunkBatcherConfig(flush_tick=datetime.timedelta(seconds=2)) if file_only else None
        self.rec = rr.RecordingStream(
            "adsmon", recording_id=f"adsmon-{Path(info.source).name}", batcher_config=batcher
        )
        sinks = []
        if self.save:
            Path(self.save).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.save)))
        if self.serve_web:
            # The rerun CLI of this environment (beside the interpreter), else the one on PATH; in a
            # session of its own so that close() stops it and the viewer binary it starts.
            beside = Path(sys.executable).with_name("rerun")
            command = [
                str(beside) if beside.exists() else "rerun",
                "--serve-web",
                "--bind",
                self.bind,
                "--port",
                str(self.grpc_port),
                "--web-viewer-port",
                str(self.web_port),
            ]
            self._server = subprocess.Popen(
                command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
            )
            time.sleep(1.0)
            self.connect = self.connect or f"rerun+http://{self.bind}:{self.grpc_port}/proxy"
        if self.spawn:
            rr.spawn(recording=self.rec, connect=False)
            self.connect = self.connect or "rerun+http://127.0.0.1:9876/proxy"
        if self.connect:
            sinks.append(rr.GrpcSink(self.connect))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint(info))
        self._static_styles()

    def _static_styles(self) -> None:
        lay = self.info.layout
        for var in lay.monitored:
            n = lay.counts[MONITORED.index(var)]
            for p in range(1, n + 1):
                colour = PROBE_COLOURS[(p - 1) % len(PROBE_COLOURS)]
                rr.log(
                    f"{var}/probe{p}",
                    rr.SeriesLines(colors=[colour], names=[f"probe {p}"], widths=[1.0]),
                    static=True,
                    recording=self.rec,
                )
                rr.log(
                    f"{var}/isolated/probe{p}",
                    rr.SeriesPoints(
                        colors=[(255, 0, 0)],
                        markers=["cross"],
                        names=[f"probe {p} isolated"],
                        marker_sizes=[3.0],
                    ),
                    static=True,
                    recording=self.rec,
                )
                rr.log(
                    f"mse/{var}/probe{p}",
                    rr.SeriesLines(colors=[colour], names=[f"probe {p}"]),
                    static=True,
                    recording=self.rec,
                )
            rr.log(
                f"{var}/fused",
                rr.SeriesLines(colors=[FUSED_COLOUR], names=["fused"], widths=[1.0]),
                static=True,
                recording=self.rec,
            )
            rr.log(
                f"{var}/estimate",
                rr.SeriesLines(colors=[ESTIMATE_COLOUR], names=["EKF estimate"], widths=[2.0]),
                static=True,
                recording=self.rec,
            )
            rr.log(
                f"mse/{var}/threshold",
                rr.SeriesLines(colors=[(0, 0, 0)], names=["threshold"], widths=[2.0]),
                static=True,
                recording=self.rec,
            )

    def write(self, batch: StepBatch, out: StepOutputs) -> None:
        for e in out.events:
            self.event(e)
        if not len(batch):
            return
        if not self.live:
            self._send(batch, out)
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
        rec, lay, k = self.rec, self.info.layout, len(batch) - 1
        slow_due = time.monotonic() - self._last_slow >= self.bars_period
        rr.set_time("t", duration=float(batch.t[k]), recording=rec)
        deg = math.degrees(1.0)
        for v, var in enumerate(MONITORED):
            if not lay.counts[v]:
                continue
            scale = 1.0 if var == "tas" else deg
            rr.log(f"{var}/estimate", rr.Scalars(out.state[k, v] * scale), recording=rec)
            # The newest reading of each probe within this chunk (air data is slower than the IMU).
            ratios = []
            for p in range(1, lay.counts[v] + 1):
                j = lay.column(var, p)
                fresh = np.flatnonzero(batch.probes_fresh[:, j])
                if len(fresh):
                    value = batch.probes[fresh[-1], j] * scale
                    rr.log(f"{var}/probe{p}", rr.Scalars(value), recording=rec)
                    if out.isolated[fresh[-1], j]:
                        rr.log(f"{var}/isolated/probe{p}", rr.Scalars(value), recording=rec)
                ratio = out.mse[k, j] / out.threshold[k, j]
                if math.isfinite(ratio):
                    rr.log(f"mse/{var}/probe{p}", rr.Scalars(ratio), recording=rec)
                ratios.append(ratio)
            fused = np.flatnonzero(np.isfinite(out.fused[:, v]))
            if len(fused):
                rr.log(f"{var}/fused", rr.Scalars(out.fused[fused[-1], v] * scale), recording=rec)
            if slow_due:  # the constant threshold line and the bars need no more than a few Hz
                rr.log(f"mse/{var}/threshold", rr.Scalars(1.0), recording=rec)
                rr.log(f"bars/{var}", rr.BarChart(np.nan_to_num(np.array(ratios), nan=0.0)), recording=rec)
        if slow_due:
            self._last_slow = time.monotonic()

    def _send(self, batch: StepBatch, out: StepOutputs) -> None:
        lay = self.info.layout
        t = batch.t
        deg = math.degrees(1.0)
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
                ok = np.isfinite(ratio)
                self._column(f"mse/{var}/probe{p}", t[ok], ratio[ok])
                ratios.append(ratio)
            self._column(f"mse/{var}/threshold", t[[0, -1]], np.ones(2))
            self._bars(var, t, np.stack(ratios, axis=1))

    def _column(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        if len(t):
            rr.send_columns(
                path,
                indexes=[rr.TimeColumn("t", duration=t)],
                columns=rr.Scalars.columns(scalars=values),
                recording=self.rec,
            )

    def _bars(self, var: str, t: np.ndarray, ratios: np.ndarray) -> None:
        # A snapshot every bars_period seconds of source time (and the last row of a live chunk).
        marks = []
        next_t = self._last_bar_t + self.bars_period
        for i in range(len(t)):
            if t[i] >= next_t:
                marks.append(i)
                next_t = t[i] + self.bars_period
        for i in marks:
            rr.set_time("t", duration=float(t[i]), recording=self.rec)
            rr.log(f"bars/{var}", rr.BarChart(np.nan_to_num(ratios[i], nan=0.0)), recording=self.rec)
        if var == self.info.layout.monitored[-1] and marks:
            self._last_bar_t = float(t[marks[-1]])

    def event(self, event: Event) -> None:
        rr.set_time("t", duration=float(event.t), recording=self.rec)
        who = f"{event.variable} probe {event.probe}" if event.probe else event.variable or "filter"
        text = f"{event.t:.2f} s  {event.kind}  {who}"
        if math.isfinite(event.mse) and math.isfinite(event.threshold):
            text += f"  (MSE {event.mse:.3g}, threshold {event.threshold:.3g}, SI)"
        if event.detail:
            text += f"  {event.detail}"
        rr.log("events", rr.TextLog(text, level=EVENT_LEVEL.get(event.kind, "INFO")), recording=self.rec)

    def close(self, counts: dict[str, int]) -> None:
        self._flush()
        self.rec.flush()
        self.rec.disconnect()
        if self._server is not None:
            os.killpg(self._server.pid, signal.SIGTERM)  # the wrapper and the viewer binary it started


#: What ``adsmon evaluate --save`` draws: per metric (key of Row.summary()), its title and format.
CAMPAIGN_METRICS = {
    "missed_detection_rate": ("missed detection rate", ".0%"),
    "delay_median_s": ("median detection delay, s", ".2f"),
    "dtp_p95": ("DTP (delay / t_max), 95th percentile", ".2f"),
    "false_alarms_per_hour": ("false alarms per flight hour", ".0f"),
    "correct_isolation_rate": ("correct isolation rate", ".0%"),
    "rms_tas_m_s": ("RMS of fused tas against truth after isolation, m/s", ".2f"),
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
