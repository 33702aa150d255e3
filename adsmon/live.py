"""The live session of ``adsmon run``: choose the vehicle, discover the layout, monitor, clean up.

:class:`LiveSession` keeps the phases apart:

1. *vehicle*: the system to monitor is the one whose HEARTBEAT says it is an aircraft (not a
   ground station, a gimbal or a camera), or ``system_id`` when given; a link whose vehicle sends
   no HEARTBEAT falls back to the first system sending IMU or ATTITUDE (a note says so);
2. *discovery*: the first ``discovery_s`` seconds of the vehicle's clock decide the layout (which
   IMU, which probes); they are then replayed so that nothing is lost;
3. *monitoring*: every sample goes through a :class:`ReorderBuffer` (the offline rule: a message
   at most ``reorder_s`` behind the newest is put back in order, a later one is counted and
   dropped) into the :class:`~adsmon.core.stream.StreamingAssembler` and the engine;
4. *finish*: the report, whatever phase the session was stopped in (a session stopped before
   monitoring began writes a report that says so).

Cleanup is guaranteed (``try/finally``): the link is closed, sinks that were started are aborted
if the session failed, and the garbage-collector tuning (only while monitoring) is undone.
"""

from __future__ import annotations

import gc
import heapq
import itertools
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from .core.assemble import AssemblyOptions, NotMonitorableError, assemble
from .core.config import EngineConfig
from .core.models import engine_for
from .core.recording import ChannelCollector, Recording
from .core.stream import StreamingAssembler
from .core.types import Event, ProbeLayout
from .sinks import RunInfo, Sink
from .sinks.report import ReportSink

#: MAV_TYPE values of things that fly (MAVLink common.xml): fixed wing, rotorcraft, VTOLs,
#: airships, balloons, rockets, flapping wings, kites, parafoils, gyrodynes.
AIRCRAFT_TYPES = frozenset(
    (1, 2, 3, 4, 7, 8, 9, 13, 14, 15, 16, 17, 19, 20, 21, 22, 23, 24, 25, 28, 29, 35, 43, 47)
)
VEHICLE_MESSAGES = frozenset(
    ("HIGHRES_IMU", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "ATTITUDE")
)
AIR_KINDS = ("tas", "eas", "alpha", "beta")
#: Steps handed to the engine at once while a backlog is read (else at each idle moment).
STEP_BATCH = 32
#: Messages kept while waiting for a monitorable stream; beyond it the newest half is kept.
MAX_BUFFERED = 20000


@dataclass(frozen=True)
class LiveOptions:
    """How a live session listens.

    Attributes
    ----------
    quiet_s : float
        Nothing received for this long (wall clock, s) is a ``data_gap``.
    discovery_s : float
        Seconds of the vehicle's clock after its first IMU sample that decide the layout.
    baud : int
        Serial baud rate.
    alert : bool
        Send a STATUSTEXT back on the link at each isolation and re-admission.
    system_id : int or None
        Monitor this MAVLink system only (None: the one whose HEARTBEAT is an aircraft's).
    reorder_s : float or None
        Re-ordering window (s of the vehicle's clock), also the delay from a sample's arrival to
        its step; None: the assembly's ``reorder_tolerance_s`` (1 s, as offline).
    heartbeat_wait_s : float
        Seconds of IMU/ATTITUDE (vehicle clock) to wait for an aircraft HEARTBEAT before
        monitoring the first system that sends them.
    """

    quiet_s: float = 2.0
    discovery_s: float = 2.0
    baud: int = 57600
    alert: bool = False
    system_id: int | None = None
    reorder_s: float | None = None
    heartbeat_wait_s: float = 3.0


class ReorderBuffer:
    """Samples back in time order within ``window_s`` before they go on to ``out``.

    Takes samples as a :class:`~adsmon.core.recording.ChannelCollector` does (``add``). A sample
    is passed on once a sample ``window_s`` newer has arrived (or at :meth:`flush`); one that
    arrives behind what was already passed on is counted (``dropped_{kind}_late``) and dropped,
    as offline; samples passed on in another order than they came are counted as
    ``reordered_{kind}`` (per channel, as offline). Untimed samples (NaN) go straight on (the
    assembler counts them).

    Parameters
    ----------
    out : object with ``add``
        The :class:`~adsmon.core.stream.StreamingAssembler`.
    window_s : float
        s of the source clock.
    """

    def __init__(self, out, window_s: float) -> None:
        self.out = out
        self.window_s = window_s
        self.counts: dict[str, int] = {}
        self._heap: list = []
        self._order = itertools.count()
        self._newest = -math.inf
        self._newest_of: dict[tuple[str, str], float] = {}
        self._released = -math.inf

    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    @staticmethod
    def _what(kind: str) -> str:
        return "air" if kind in AIR_KINDS else kind

    def add(
        self, kind: str, label: str, t: float, values, priority: int = 1, estimated: bool = False
    ) -> None:
        """Take one sample (the :meth:`ChannelCollector.add` signature)."""
        if t != t:
            self.out.add(kind, label, t, values, priority, estimated)
            return
        if t < self._released:
            self._count(f"dropped_{self._what(kind)}_late")
            return
        key = (kind, label)
        if t < self._newest_of.get(key, -math.inf):
            self._count(f"reordered_{self._what(kind)}")
        else:
            self._newest_of[key] = t
        heapq.heappush(self._heap, (t, next(self._order), kind, label, values, priority, estimated))
        self._newest = max(self._newest, t)
        self._release(self._newest - self.window_s)

    def _release(self, up_to: float) -> None:
        heap = self._heap
        while heap and heap[0][0] <= up_to:
            t, _, kind, label, values, priority, estimated = heapq.heappop(heap)
            self._released = t
            self.out.add(kind, label, t, values, priority, estimated)

    def flush(self) -> None:
        """Pass everything on (the link went quiet, or the session ends)."""
        self._release(math.inf)

    def not_a_probe(self, kind: str, label: str, reason: str | None) -> None:
        """What the adapter says is not a sensor goes straight on."""
        self.out.not_a_probe(kind, label, reason)

    def new_session(self) -> None:
        """The vehicle rebooted: what is held goes out first, then the clock starts again."""
        self.flush()
        self._newest = -math.inf
        self._newest_of.clear()
        self._released = -math.inf
        self.out.new_session()


class VehicleChooser:
    """Which MAVLink system is the vehicle: by HEARTBEAT, by ``--system-id``, else the first sender.

    Parameters
    ----------
    system_id : int or None
        Forced choice.
    wait_s : float
        Seconds of a sender's own IMU/ATTITUDE clock to wait for an aircraft HEARTBEAT before
        falling back to it (a sender that announced itself as something else is never taken).
    """

    def __init__(self, system_id: int | None = None, wait_s: float = 3.0) -> None:
        self.system = system_id
        self.how = f"given by --system-id {system_id}" if system_id is not None else ""
        self.wait_s = wait_s
        self.aircraft: dict[int, int] = {}  # system -> MAV_TYPE, in order of first HEARTBEAT
        self.not_aircraft: dict[int, int] = {}
        self._span: dict[int, tuple[float, float]] = {}
        self._first_sender: int | None = None

    @property
    def chosen_without_heartbeat(self) -> bool:
        return self.how.startswith("no aircraft")

    @property
    def seen_any(self) -> bool:
        return bool(self.aircraft or self.not_aircraft or self._span)

    def observe(self, msg) -> None:
        """Note what a message says about its sender."""
        mtype = msg.get_type()
        src = msg.get_srcSystem()
        if mtype == "HEARTBEAT":
            if msg.type in AIRCRAFT_TYPES:
                self.aircraft.setdefault(src, msg.type)
            else:
                self.not_aircraft.setdefault(src, msg.type)
        elif mtype in VEHICLE_MESSAGES:
            if self._first_sender is None:
                self._first_sender = src
            boot = getattr(msg, "time_boot_ms", None)
            t = boot * 1e-3 if boot is not None else getattr(msg, "time_usec", 0) * 1e-6
            first, _ = self._span.get(src, (t, t))
            self._span[src] = (min(first, t), t)

    def choose(self) -> int | None:
        """The vehicle, once known (None while still waiting)."""
        if self.system is not None:
            return self.system
        if self.aircraft:
            self.system, mav_type = next(iter(self.aircraft.items()))
            self.how = f"chosen by its HEARTBEAT (MAV_TYPE {mav_type})"
            return self.system
        for src, (first, last) in self._span.items():
            if src not in self.not_aircraft and src not in self.aircraft and last - first >= self.wait_s:
                self.system = src
                self.how = (
                    "no aircraft HEARTBEAT received: the first system sending IMU/ATTITUDE "
                    "(--system-id to choose another)"
                )
                return src
        return None


class LiveSession:
    """One ``adsmon run``: a live link through discovery and monitoring to the report.

    Parameters
    ----------
    connection : str
        A pymavlink connection string.
    config : EngineConfig or None
    options : AssemblyOptions or None
    injection : adsmon.service.Injection or None
    sinks : iterable of Sink
        Besides the report (the session adds a MAVLink alert sink with ``live.alert``).
    report_path : path or None
    live : LiveOptions or None
    on_status : callable or None
        Receives one-line status messages (what is happening to the link and the session).
    """

    def __init__(
        self,
        connection: str,
        config: EngineConfig | None = None,
        options: AssemblyOptions | None = None,
        injection=None,
        sinks: Iterable[Sink] = (),
        report_path: str | Path | None = None,
        live: LiveOptions | None = None,
        on_status: Callable[[str], None] | None = None,
    ) -> None:
        from .sources.mavlink import LiveLink

        self.connection = connection
        self.config = config or EngineConfig()
        self.options = options or AssemblyOptions()
        self.injection = injection
        self.live = live or LiveOptions()
        self.on_status = on_status
        self.link = LiveLink(connection, baud=self.live.baud, quiet_s=self.live.quiet_s)
        sinks = list(sinks)
        if self.live.alert:
            from .sinks.mavlink import MavlinkAlertSink

            sinks.append(MavlinkAlertSink(lambda: self.link.connection_object))
        self.report = ReportSink(report_path)
        self.sinks: list = [self.report, *sinks]
        self.vehicle = VehicleChooser(self.live.system_id, self.live.heartbeat_wait_s)
        self.extra = {"link_gaps": 0, "link_reopened": 0}
        # Discovery
        self._source_counts: dict[str, int] = {}
        self._collector = ChannelCollector()
        self._discovery_adapter = None
        self._buffered: list = []
        self._next_attempt_t = -math.inf
        self._waiting_for = ""
        self._pending_events: list[Event] = []
        # Monitoring
        self.stream: StreamingAssembler | None = None
        self._reorder: ReorderBuffer | None = None
        self._adapter = None
        self._engine = None
        self._injector = None
        self._last_t = math.nan
        self._steps_taken = 0
        self._other_senders: set[int] = set()
        self._started_sinks: list = []
        self._closed = False
        self._gc_saved: tuple | None = None
        self._last_full_gc = time.monotonic()

    # -- helpers ----------------------------------------------------------------------------------
    def _status(self, text: str) -> None:
        if self.on_status is not None:
            self.on_status(text)

    def _event(self, event: Event) -> None:
        if self.stream is None:
            self._pending_events.append(event)
            return
        for s in self.sinks:
            s.event(event)

    def _vehicle_t(self) -> float:
        """The newest time of the vehicle's clock seen (NaN before any)."""
        if self.stream is not None:
            return self._last_t
        span = self._collector.first_and_last("imu")
        return span[1] if span is not None else math.nan

    # -- the run ----------------------------------------------------------------------------------
    def run(self, should_stop: Callable[[], bool] = lambda: False) -> dict:
        """Tail the link until ``should_stop()``; returns the report (also written if a path was given)."""
        from .service import warm_up
        from .sources.adapter import MavlinkAdapter
        from .sources.mavlink import LinkEvent

        self._discovery_adapter = MavlinkAdapter(self._collector, self._source_counts)
        try:
            self.link.open()  # first: what arrives while the kernel loads waits in the socket
            warm_up()  # load the compiled kernel now, not while monitoring
            self._status(f"listening on {self.connection}")
            for item in self.link.messages(should_stop, idle=True):
                if item is None:
                    self._idle()
                elif isinstance(item, LinkEvent):
                    self._link_event(item)
                else:
                    self._message(item)
            return self._finish()
        finally:
            self._cleanup()

    def _idle(self) -> None:
        if self.stream is not None:
            self._step()
        if self.stream is not None and time.monotonic() - self._last_full_gc > 60.0:
            gc.collect()
            self._last_full_gc = time.monotonic()

    def _link_event(self, item) -> None:
        if item.kind == "data_gap":
            t = self._vehicle_t()
            if self.stream is not None:
                self._reorder.flush()
                self.stream.flush()
                self._step()
                t = self._last_t
            if t == t:  # a gap in the vehicle's data (the quiet before it is none)
                self.extra["link_gaps"] += 1
                self._event(Event(t, "data_gap", detail=item.detail))
        elif item.kind == "reopened":
            self.extra["link_reopened"] += 1
        self._status(f"{item.kind}: {item.detail}")

    def _message(self, msg) -> None:
        self.vehicle.observe(msg)
        if self.vehicle.system is None:
            if self.vehicle.choose() is None:
                self._keep(msg)
                return
            self._vehicle_chosen()
        if msg.get_srcSystem() != self.vehicle.system:
            self._other(msg)
            return
        if self.stream is not None:
            self._adapter.feed(msg)
            # Steps go to the engine when the socket is idle, or in batches while a backlog is
            # read (one engine call per step would fall behind a fast link on a busy machine).
            if self.stream.counts.get("imu", 0) - self._steps_taken >= STEP_BATCH:
                self._step()
            return
        self._discover(msg)

    def _keep(self, msg) -> None:
        self._buffered.append(msg)
        if len(self._buffered) > MAX_BUFFERED:
            self._buffered = self._buffered[-MAX_BUFFERED // 2 :]

    def _vehicle_chosen(self) -> None:
        self._status(f"vehicle: system {self.vehicle.system} ({self.vehicle.how})")
        buffered, self._buffered = self._buffered, []
        for m in buffered:
            if m.get_srcSystem() == self.vehicle.system:
                self._discover(m)
            else:
                self._other(m)

    def _other(self, msg) -> None:
        """A message of another system: counted; a new sender of IMU or ATTITUDE is said once."""
        mtype = msg.get_type()
        src = msg.get_srcSystem()
        if mtype == "BAD_DATA":
            self._count_source("bad_data")
            return
        if mtype == "HEARTBEAT":
            if self.vehicle.chosen_without_heartbeat and src in self.vehicle.aircraft:
                self._report_sender(
                    src,
                    f"system {src} announces an aircraft by its HEARTBEAT, but system "
                    f"{self.vehicle.system} (no HEARTBEAT) is monitored: --system-id {src} to monitor it",
                )
            return
        self._count_source("other_system")
        if mtype in VEHICLE_MESSAGES:
            self._report_sender(
                src, f"system {src} also sends {mtype}: ignored, monitoring system {self.vehicle.system}"
            )

    def _report_sender(self, src: int, text: str) -> None:
        if src in self._other_senders:
            return
        self._other_senders.add(src)
        self._status(text)
        t = self._vehicle_t()
        self._event(Event(t if t == t else 0.0, "other_sender", detail=text))

    def _count_source(self, key: str) -> None:
        counts = self._adapter.counts if self._adapter is not None else self._source_counts
        counts[key] = counts.get(key, 0) + 1

    # -- discovery --------------------------------------------------------------------------------
    def _discover(self, msg) -> None:
        from .sources.adapter import MavlinkAdapter

        self._discovery_adapter.feed(msg)
        self._buffered.append(msg)
        # Discovery lasts discovery_s of the source's own clock after the first IMU sample, so
        # that every periodic message has shown up whatever the replay speed.
        imu_t = self._collector.first_and_last("imu")
        if imu_t is None or imu_t[1] - imu_t[0] < self.live.discovery_s or imu_t[1] < self._next_attempt_t:
            return
        recording = Recording(self.connection, "live", self._collector.channels(), dict(self._source_counts))
        try:
            assembly = assemble(recording, self.config, self.options)
        except NotMonitorableError as exc:
            # Not yet (no airspeed, say): try again after another second of the source's clock,
            # not on every message (each attempt assembles everything buffered so far).
            self._next_attempt_t = imu_t[1] + 1.0
            self._waiting_for = str(exc).split(": ", 1)[-1]
            self._status(f"waiting: {exc}")
            if len(self._buffered) > MAX_BUFFERED:  # waiting long: the newest messages only
                self._buffered = self._buffered[-MAX_BUFFERED // 2 :]
                self._source_counts = {}
                self._collector = ChannelCollector()
                self._discovery_adapter = MavlinkAdapter(self._collector, self._source_counts)
                for m in self._buffered:
                    self._discovery_adapter.feed(m)
            return
        self._start_monitoring(assembly)

    # -- monitoring -------------------------------------------------------------------------------
    def _start_monitoring(self, assembly) -> None:
        from .service import _injector, _run_info, with_log_parameters
        from .sources.adapter import MavlinkAdapter

        self.config = with_log_parameters(self.config, assembly)
        layout = assembly.layout
        injected = None
        if self.injection is not None:
            t0 = float(assembly.batch.t[0])
            onset = self.injection.fault_at_s if self.injection.fault_at_s is not None else 60.0
            self._injector, injected = _injector(self.injection, assembly, t0, onset)
            layout = self._injector.layout
        self._engine = engine_for(layout, assembly.batch.velocity is not None, self.config)
        info = _run_info(self.connection, assembly, layout, self.config, injected, live=True)
        info.notes.insert(0, f"vehicle: MAVLink system {self.vehicle.system}, {self.vehicle.how}")
        for s in self.sinks:
            s.start(info)
            self._started_sinks.append(s)
        self.stream = StreamingAssembler(assembly.plan)
        window = self.live.reorder_s if self.live.reorder_s is not None else self.options.reorder_tolerance_s
        self._reorder = ReorderBuffer(self.stream, window)
        live_counts: dict[str, int] = {}
        live_counts.update({k: v for k, v in self._source_counts.items() if k == "other_system"})
        self._adapter = MavlinkAdapter(self._reorder, live_counts)
        buffered, self._buffered = self._buffered, []
        for m in buffered:
            self._adapter.feed(m)
        self._source_counts = live_counts
        pending, self._pending_events = self._pending_events, []
        for e in pending:
            for s in self.sinks:
                s.event(e)
        self._step()
        self._tune_gc()
        self._status(f"monitoring {', '.join(layout.monitored)} from {self.connection}")

    def _step(self) -> None:
        batch = self.stream.take()
        if batch is None:
            return
        if self._injector is not None:
            batch = self._injector(batch)
        self._steps_taken += len(batch)
        out = self._engine.run(batch)
        for s in self.sinks:
            s.write(batch, out)
        self._last_t = float(batch.t[-1])

    def _tune_gc(self) -> None:
        # The collector's automatic full sweeps stall the loop for tens of milliseconds (the p99
        # latency of a 400 Hz link): freeze what lives for the whole run, leave the cheap young
        # collections automatic, and sweep the old generation ourselves once a minute when idle.
        self._gc_saved = gc.get_threshold()
        gc.collect()
        gc.freeze()
        gc.set_threshold(700, 10, 1_000_000_000)
        self._last_full_gc = time.monotonic()

    # -- the end ----------------------------------------------------------------------------------
    def _finish(self) -> dict:
        link_counts = {f"link_{k}": v for k, v in sorted(self.link.counts.items())}
        if self.stream is None:
            return self._finish_unmonitored(link_counts)
        self._reorder.flush()
        self.stream.flush()
        self._step()
        from .service import _counts

        stream_counts = dict(self.stream.counts)
        for k, v in self._reorder.counts.items():
            stream_counts[k] = stream_counts.get(k, 0) + v
        counts = _counts(
            stream_counts, self._source_counts, self._engine.counts, {**self.extra, **link_counts}
        )
        self._closed = True
        for s in self.sinks:
            s.close(counts)
        return self.report.report

    def _finish_unmonitored(self, link_counts: dict) -> dict:
        """Stopped before monitoring began: a report that says why, nothing else written."""
        system = self.vehicle.system
        if system is None:
            reason = "no vehicle seen on the link" if self.vehicle.seen_any else "nothing received"
        elif not self._collector.first_and_last("imu"):
            reason = f"no IMU data from system {system}"
        else:
            reason = self._waiting_for or (
                f"discovery not finished ({self.live.discovery_s:g} s of the vehicle's IMU decide the layout)"
            )
        note = f"stopped before monitoring began: {reason}"
        self._status(note)
        info = RunInfo(
            source=self.connection,
            layout=ProbeLayout((0, 0, 0)),
            probe_labels={},
            config=self.config,
            notes=[note],
            model="none (not monitored)",
            live=True,
        )
        self.report.start(info)
        counts = {"imu": 0, "air": 0, "attitude": 0, "rejected": 0, "gaps": 0}
        counts.update({f"source_{k}": v for k, v in sorted(self._source_counts.items())})
        counts.update({**self.extra, **link_counts})
        for e in self._pending_events:
            self.report.event(e)
        self._closed = True
        self.report.close(counts)
        return self.report.report

    def _cleanup(self) -> None:
        self.link.close()
        if self._gc_saved is not None:
            gc.set_threshold(*self._gc_saved)
            gc.unfreeze()
            self._gc_saved = None
        if not self._closed:
            for s in self._started_sinks:
                abort = getattr(s, "abort", None)
                if abort is not None:
                    try:
                        abort()
                    except Exception:  # noqa: BLE001 - cleanup after a failure must not mask it
                        pass
