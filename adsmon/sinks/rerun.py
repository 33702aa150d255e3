"""The Rerun sink: the only module that imports rerun.

Entities (timeline ``t``, the source clock in seconds; angles in degrees):

- ``{var}/probe{p}``, ``{var}/fused``, ``{var}/estimate``: each probe's reading, the fused value
  (eq. 30) and the EKF estimate, for ``var`` in tas, alpha, beta;
- ``{var}/isolated/probe{p}``: red crosses on a probe's reading while it is isolated;
- ``mse/{var}/probe{p}``: the probe's innovation MSE divided by its threshold (1 = threshold),
  ``mse/{var}/threshold`` the line at 1;
- ``bars/{var}``: a bar per probe, MSE over threshold, now;
- ``events``: the text log of isolations, re-admissions, gaps, resets.

Offline, whole chunks go in with ``send_columns``; live, rows are buffered and sent at most
``live_hz`` times a second, so the viewer never slows the engine. The layout (:func:`blueprint`)
is kept apart from the logging.
"""

from __future__ import annotations

import math
import subprocess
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
        self._pending: list[tuple[StepBatch, StepOutputs]] = []
        self._last_send = -math.inf
        self._last_bar_t = -math.inf
        self._server: subprocess.Popen | None = None

    def start(self, info: RunInfo) -> None:
        self.info = info
        self.rec = rr.RecordingStream("adsmon", recording_id=f"adsmon-{Path(info.source).name}")
        sinks = []
        if self.save:
            Path(self.save).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.save)))
        if self.serve_web:
            self._server = subprocess.Popen(
                [
                    "rerun",
                    "--serve-web",
                    "--bind",
                    self.bind,
                    "--port",
                    str(self.grpc_port),
                    "--web-viewer-port",
                    str(self.web_port),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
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
        self._pending.append((batch, out))
        now = time.monotonic()
        if now - self._last_send >= self.live_period:
            self._flush()
            self._last_send = now

    def _flush(self) -> None:
        if not self._pending:
            return
        if len(self._pending) == 1:
            batch, out = self._pending[0]
        else:
            batch = _concat_batches([b for b, _ in self._pending])
            out = _concat_outputs([o for _, o in self._pending])
        self._pending = []
        self._send(batch, out)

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
        if self.live and (not marks or marks[-1] != len(t) - 1):
            marks.append(len(t) - 1)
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
            self._server.terminate()


def _concat_batches(batches: list[StepBatch]) -> StepBatch:
    return StepBatch(
        *(
            np.concatenate([getattr(b, f) for b in batches])
            for f in ("t", "imu", "attitude", "attitude_fresh", "probes", "probes_fresh", "gravity")
        )
    )


def _concat_outputs(outs: list[StepOutputs]) -> StepOutputs:
    from ..core.types import concat_outputs

    return concat_outputs(outs)
