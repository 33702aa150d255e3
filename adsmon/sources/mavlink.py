"""MAVLink transport: telemetry logs (.tlog) and live links, through pymavlink.

Connection strings are pymavlink's, as MAVProxy and mavlogdump accept them: ``udpin:0.0.0.0:14550``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, or a serial device (``/dev/ttyUSB0``,
with a baud rate). Message meaning is in :mod:`adsmon.sources.adapter`.
"""

from __future__ import annotations

import collections
import contextlib
import io
import math
import os
import select
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from ..core.recording import ChannelCollector, Recording
from . import fast_mavlink
from .adapter import MAVLINK_TYPES, MavlinkAdapter
from .errors import SourceError
from .progress import ReadProgress, TrackedFile, collector_paused, read_whole_file

#: Stop reading after this many exceptions in a row from the parser (a file that is all garbage).
MAX_CONSECUTIVE_ERRORS = 1000
#: Fewer valid messages than this, outnumbered by invalid stretches: noise that parsed by chance.
MIN_VALID_MESSAGES = 10
READ_TYPES = (*MAVLINK_TYPES, "BAD_DATA")
RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024


#: pymavlink's network link types, each ``TYPE:HOST:PORT``; anything without a type is a serial device.
NETWORK_LINKS = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")


def check_connection(connection: str, what: str = "CONNECTION") -> str:
    """Check a connection string's form before opening it; returns it unchanged.

    Raises
    ------
    SourceError
        One line naming ``what`` and the problem (unknown link type, no port, a bad port).
    """
    kind, sep, rest = connection.partition(":")
    if not sep or "/" in kind or "\\" in kind or (len(kind) == 1 and rest.startswith("\\")):
        return connection  # a serial device: /dev/ttyUSB0, COM3, ...
    if kind not in NETWORK_LINKS:
        raise SourceError(
            f"{what} {connection}: unknown link type '{kind}' "
            f"({', '.join(NETWORK_LINKS)}, or a serial device)"
        )
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise SourceError(f"{what} {connection}: expected {kind}:HOST:PORT")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise SourceError(f"{what} {connection}: port '{port}' is not a number from 1 to 65535")
    return connection


def read_tlog(
    path: str | Path,
    tracker: ReadProgress | None = None,
    fast: bool = True,
    on_part: Callable[[Recording], None] | None = None,
) -> Recording:
    """Read a MAVLink telemetry log into channels (only the message types the adapter needs).

    ``tracker`` is told the file offset as reading goes (progress bar, stall guard). With
    ``fast`` (the default) the file is scanned by :mod:`adsmon.sources.fast_mavlink`, which gives
    the Recording pymavlink gives, tens of times sooner; pymavlink's own reader is used when
    ``fast`` is off or the fast path declines the file (see
    :func:`~adsmon.sources.fast_mavlink.fast_path_refusal`). ``on_part``, if given, is handed
    the Recording of the frames converted so far at each of :data:`PART_ENDS` (fractions of
    the file's frames), while the rest is still converted (the fast path only, on files of at
    least :data:`PARTS_MIN_FRAMES` frames; the Recording returned is the same either way).
    """
    path = Path(path)
    if fast:
        try:
            data = read_whole_file(path, tracker)
        except OSError as exc:
            raise SourceError(f"{path}: cannot open: {exc.strerror or exc}") from None
        if not fast_mavlink.fast_path_refusal(data, MAVLINK_TYPES):
            return _read_tlog_fast(path, data, tracker, on_part)
    return _read_tlog_pymavlink(path, tracker)


#: Where a long log's frames are cut when someone takes the Recording of what was read so far
#: (:func:`read_tlog`'s ``on_part``), as fractions of its frames: the first part short, so that
#: what is done with it starts early; and the fewest frames for it: a short log is read sooner
#: than anything done with its parts would save.
PART_ENDS = (0.125, 0.375, 0.625, 0.875)
PARTS_MIN_FRAMES = 100_000


def _recording(
    path: Path, collector: ChannelCollector, counts: dict, valid: int, invalid: int, system: int | None
) -> Recording:
    if valid == 0 or (valid < MIN_VALID_MESSAGES and invalid > valid):
        raise SourceError(
            f"{path}: not a MAVLink telemetry log ({valid} valid messages, {invalid} stretches of "
            "bytes that are not MAVLink)"
        )
    notes = []
    if counts.get("bad_data"):
        notes.append(f"{counts['bad_data']} stretches of bytes were not valid MAVLink (CRC or framing)")
    return Recording(str(path), "tlog", collector.channels(), counts, notes, system_id=system)


def _read_tlog_fast(
    path: Path,
    data: np.ndarray,
    tracker: ReadProgress | None,
    on_part: Callable[[Recording], None] | None = None,
) -> Recording:
    counts: dict[str, int] = {}
    collector = ChannelCollector()
    adapter = MavlinkAdapter(collector, counts)
    module, switch = fast_mavlink.dialect_for(fast_mavlink.first_marker(data))
    crc_extra, wanted, classes = fast_mavlink.tables(module, MAVLINK_TYPES)
    if tracker is not None:
        # The whole file is read; the scan ends by construction (each step consumes a byte) and
        # what follows is one pass over its frames: nothing left for the stall guard to watch.
        tracker.parsed = True
    scan = fast_mavlink.scan_tlog(data, crc_extra, wanted, switch, time.time())
    bad, received, errors, switched = (int(v) for v in scan[5])
    if switched:
        # What pymavlink does on a file's first 0xFD frame, for the whole process (later links
        # and logs then parse as MAVLink 2, as they would have after pymavlink read this one).
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect(mavutil.current_dialect)
    table = fast_mavlink.FrameTable(module, classes, scan)
    with collector_paused():
        # In parts, the adapter carries the vehicle, the clock and the judgement of the air data from
        # one to the next: the channels are those of one feed (a test checks).
        in_parts = on_part is not None and len(table) >= PARTS_MIN_FRAMES
        ends = [int(len(table) * end) for end in PART_ENDS] if in_parts else []
        for first, end in zip([0, *ends], [*ends, len(table)], strict=True):
            adapter.feed_table(table if end - first == len(table) else table.part(first, end))
            if end < len(table):
                so_far = collector.channels()
                on_part(Recording(str(path), "tlog", so_far, dict(counts), [], system_id=adapter.system))
    if bad:
        counts["bad_data"] = bad
    return _recording(path, collector, counts, received - errors, errors, adapter.system)


def _read_tlog_pymavlink(path: Path, tracker: ReadProgress | None) -> Recording:
    counts: dict[str, int] = {}
    collector = ChannelCollector()
    adapter = MavlinkAdapter(collector, counts)
    try:
        log = mavutil.mavlogfile(str(path), robust_parsing=True)
    except OSError as exc:
        raise SourceError(f"{path}: cannot open: {exc.strerror or exc}") from None
    if tracker is not None:
        # recv_match skips the types not asked for internally: follow the file, not the messages.
        log.f = TrackedFile(log.f, tracker)
    errors = 0
    types = set(READ_TYPES)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            while True:
                try:
                    msg = log.recv_match(type=types)
                except Exception:  # noqa: BLE001 - pymavlink raises many kinds on corrupt bytes
                    errors += 1
                    counts["parse_errors"] = counts.get("parse_errors", 0) + 1
                    if errors >= MAX_CONSECUTIVE_ERRORS:
                        break
                    continue
                if msg is None:
                    break
                errors = 0
                adapter.feed(msg)
        valid = log.mav.total_packets_received - log.mav.total_receive_errors
        invalid = log.mav.total_receive_errors
    finally:
        log.close()
    if tracker is not None:
        tracker.parsed = True
    return _recording(path, collector, counts, valid, invalid, adapter.system)


@dataclass(frozen=True)
class LinkEvent:
    """Something that happened to a live link (not a message).

    ``kind`` is ``data_gap`` (nothing received for ``quiet_s`` after data had flowed, or a dropped
    stream link), ``no_data`` (nothing received yet ``quiet_s`` after opening: not a gap, said
    once), ``reopened`` or ``open_failed``; ``wall_s`` is the local wall clock (s), ``detail`` a
    one-line explanation.
    """

    kind: str
    wall_s: float
    detail: str = ""


#: adsmon's own identity on a link: not 255 (MAVProxy's, QGroundControl's and Mission Planner's
#: default, which a router may take for its own), a ground-station component (QGroundControl's).
ADSMON_SYSTEM_ID = 245
ADSMON_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
HEARTBEAT_PERIOD_S = 1.0


class LiveLink:
    """A live MAVLink link that survives going quiet and dropping.

    It sends a ground-station HEARTBEAT (system :data:`ADSMON_SYSTEM_ID`, component
    :data:`ADSMON_COMPONENT_ID`) once a second, so that a peer that waits to be spoken to (a
    ``udpin`` output of MAVProxy, for ``udpout:``) starts sending. On UDP each datagram is parsed
    on its own: bytes of a bad datagram never swallow the next one; such datagrams are counted in
    ``counts["bad_datagrams"]`` (and their bytes come out as BAD_DATA messages).

    Parameters
    ----------
    connection : str
        A pymavlink connection string.
    baud : int
        For serial devices.
    quiet_s : float
        Nothing received for this long is a ``data_gap``; stream links (TCP, serial) are then
        closed and re-opened (UDP sockets stay open: a restarted sender simply sends again).
    reopen_s : float
        Wait between attempts to re-open.
    heartbeat : bool
        Send the HEARTBEAT.
    """

    def __init__(
        self,
        connection: str,
        baud: int = 57600,
        quiet_s: float = 2.0,
        reopen_s: float = 0.5,
        heartbeat: bool = True,
    ) -> None:
        self.connection = connection
        self.baud = baud
        self.quiet_s = quiet_s
        self.reopen_s = reopen_s
        self.heartbeat = heartbeat
        self.counts: dict[str, int] = {}
        self._conn = None
        self._datagram = connection.startswith(("udp", "udpin", "udpout", "udpbcast"))
        self._pending: collections.deque = collections.deque()
        self._next_heartbeat = -math.inf

    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def open(self) -> None:
        """Open (or re-open) the link; raises SourceError with one line on failure."""
        self.close()
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                kwargs = {
                    "baud": self.baud,
                    "source_system": ADSMON_SYSTEM_ID,
                    "source_component": ADSMON_COMPONENT_ID,
                    "robust_parsing": True,
                }
                if self.connection.startswith("tcp:"):
                    kwargs.update(retries=0)
                self._conn = mavutil.mavlink_connection(self.connection, **kwargs)
            sock = getattr(self._conn, "port", None)
            if self._datagram and isinstance(sock, socket.socket):
                # Room for a few seconds of a fast link while the monitor starts up.
                with contextlib.suppress(OSError):
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except Exception as exc:  # noqa: BLE001 - sockets and serial ports fail in many ways
            raise SourceError(f"{self.connection}: cannot open link: {exc}") from None
        self._next_heartbeat = -math.inf

    def close(self) -> None:
        """Close the link (safe to call twice)."""
        self._pending.clear()
        if self._conn is not None:
            with contextlib.suppress(Exception):
                self._conn.close()
            self._conn = None

    @property
    def connection_object(self):
        """The pymavlink connection (for sending alerts back on the link)."""
        return self._conn

    def _send_heartbeat(self) -> None:
        now = time.monotonic()
        if not self.heartbeat or self._conn is None or now < self._next_heartbeat:
            return
        self._next_heartbeat = now + HEARTBEAT_PERIOD_S
        try:
            self._conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
            self._count("heartbeats_sent")
        except Exception:  # noqa: BLE001 - a link that cannot send yet (or any more) still receives
            pass

    def _datagram_messages(self, timeout_s: float) -> None:
        """Read one datagram (waiting up to ``timeout_s``) and queue its messages."""
        conn = self._conn
        if timeout_s > 0:
            ready, _, _ = select.select([conn.port], [], [], timeout_s)
            if not ready:
                return
        data = conn.recv()
        if not data:
            return
        if conn.first_byte:
            conn.auto_mavlink_version(data)
        mav = conn.mav
        # A fresh parser state for every datagram: a message cut short in one datagram must not
        # take the bytes of the next one as its own.
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        bad = False
        chunk = data
        while True:
            try:
                msg = mav.parse_char(chunk)
            except Exception:  # noqa: BLE001 - pymavlink raises many kinds on corrupt bytes
                msg = mavutil.mavlink.MAVLink_bad_data(bytearray(data), "unparseable datagram")
                mav.buf = bytearray()
                mav.buf_index = 0
            chunk = b""
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                bad = True
            msg._timestamp = time.time()  # what mavutil's post_message adds that a reader uses
            self._pending.append(msg)
            if not mav.buf_len():
                break
        if mav.buf_len():
            bad = True
            leftover = bytearray(mav.buf[mav.buf_index :])
            self._pending.append(mavutil.mavlink.MAVLink_bad_data(leftover, "datagram ends inside a message"))
        if bad:
            self._count("bad_datagrams")

    def _receive(self, blocking: bool):
        if self._datagram and isinstance(getattr(self._conn, "port", None), socket.socket):
            if not self._pending:
                self._datagram_messages(0.05 if blocking else 0.0)
            return self._pending.popleft() if self._pending else None
        # pymavlink prints about EOFs and reconnects; keep that off the user's terminal.
        with contextlib.redirect_stdout(io.StringIO()):
            if blocking:
                return self._conn.recv_match(blocking=True, timeout=0.05)
            return self._conn.recv_match(blocking=False)

    def messages(self, should_stop: Callable[[], bool] = lambda: False, idle: bool = False) -> Iterator:
        """Yield pymavlink messages and :class:`LinkEvent` until ``should_stop()`` is true.

        With ``idle=True``, also yield None each time no message is waiting (the caller may then
        finish what it has: nothing more of the same instant is about to arrive).
        """
        last_rx = time.monotonic()
        quiet_reported = False
        received_any = False
        while not should_stop():
            if self._conn is None:
                try:
                    self.open()
                    yield LinkEvent("reopened", time.time(), self.connection)
                except SourceError as exc:
                    yield LinkEvent("open_failed", time.time(), str(exc))
                    time.sleep(self.reopen_s)
                    continue
            self._send_heartbeat()
            try:
                msg = self._receive(blocking=False) if idle else None
                if msg is None and idle:
                    yield None  # never inside the stdout redirection: the caller may print
                    if should_stop():
                        break
                if msg is None:
                    msg = self._receive(blocking=True)
            except Exception as exc:  # noqa: BLE001 - a dropped stream link
                if received_any and not quiet_reported:
                    yield LinkEvent("data_gap", time.time(), f"{self.connection}: link lost: {exc}")
                quiet_reported = True
                self.close()
                time.sleep(self.reopen_s)
                continue
            now = time.monotonic()
            if msg is None:
                if not quiet_reported and now - last_rx > self.quiet_s:
                    quiet_reported = True
                    if received_any:
                        yield LinkEvent(
                            "data_gap", time.time(), f"{self.connection}: nothing for {self.quiet_s:g} s"
                        )
                        if not self._datagram:
                            self.close()
                    else:
                        # The quiet before the first data is no gap in the data.
                        yield LinkEvent("no_data", time.time(), f"{self.connection}: nothing received yet")
                continue
            last_rx = now
            quiet_reported = False
            received_any = True
            yield msg
