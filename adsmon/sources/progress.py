"""Where a reader is in its file: the stall guard and the reading progress a user sees.

A parser stuck on a corrupt file (seen with pyulog on bit-flipped headers) is recognised by its
lack of progress, not by the wall clock: the furthest file offset it has reached stops growing
while the reading thread keeps burning CPU. A busy machine or a slow companion computer slows a
parser down but never stops its offset, so a valid log is never called corrupt for being slow.
"""

from __future__ import annotations

import contextlib
import gc
import signal
import threading
import time
from collections.abc import Callable, Iterator

#: CPU seconds the reading thread may spend without reaching a new file offset before the parser
#: is declared stuck. A byte-by-byte resync over pyulog's largest message (64 KiB) takes < 1 s;
#: a bit-flipped ULog whose definitions seek back before themselves loops for ever.
STALL_CPU_S = 5.0
#: How often the guard looks (wall clock; the decision itself counts CPU time only).
CHECK_EVERY_S = 0.5
#: What a sampled offset must gain to count as progress, bytes: pyulog's largest message.
SAMPLED_ADVANCE_BYTES = 1 << 16
#: A progress callback is told at most this many times over a file (1/200 of it at a time).
REPORT_STEPS = 200

ProgressCallback = Callable[[int, int], None]
"""``callback(bytes_read, total_bytes)``: reading progress, for a progress bar."""


class ParserStalled(BaseException):  # not an Exception: parsers that catch those must not swallow it
    """Raised in the reading thread when the parser stopped advancing through the file."""


class ReadProgress:
    """The furthest offset a reader has reached in a file of ``total_bytes`` bytes.

    Readers call :meth:`at` with their current offset as they go (it only ever moves the mark
    forward); the optional ``callback`` is told ``(bytes, total_bytes)`` every 1/200 of the file.
    """

    def __init__(self, total_bytes: int, callback: ProgressCallback | None = None) -> None:
        self.total_bytes = max(int(total_bytes), 0)
        self.furthest = 0
        #: Set by the reader once its parser is through the file (what follows cannot loop).
        self.parsed = False
        self._callback = callback
        self._step = max(self.total_bytes // REPORT_STEPS, 1)
        self._next_report = 0
        self._followed = None
        #: Set while a stall guard checks (and so polls) this progress.
        self.polled = False

    @property
    def reporting(self) -> bool:
        """Whether a callback is told the progress."""
        return self._callback is not None

    def at(self, offset: int) -> None:
        """The reader is at byte ``offset`` of the file."""
        if offset > self.furthest:
            self.furthest = offset
            if self._callback is not None and offset >= self._next_report:
                self._next_report = offset + self._step
                self._callback(min(offset, self.total_bytes), self.total_bytes)

    def follow(self, file) -> None:
        """Take the offset from ``file.tell()`` at each :meth:`poll` (None: stop): for a parser
        making many small reads, which a wrapper that counts them would slow down twofold (pyulog).
        Only while :attr:`polled`; the mark is then the furthest offset sampled at the guard's checks
        (a parser looping over a stretch still stops: new highs within it come ever more rarely)."""
        self._followed = file

    @property
    def sampled(self) -> bool:
        """The mark comes from :meth:`poll` (a followed file), not from every read."""
        return self._followed is not None

    def poll(self) -> None:
        """Move the mark to the followed file's offset (the stall guard calls it at each check)."""
        file = self._followed
        if file is not None:
            with contextlib.suppress(OSError, ValueError):  # closed meanwhile
                self.at(file.tell())

    @contextlib.contextmanager
    def reading(self, file) -> Iterator:
        """The file object to hand a parser that makes many small reads (pyulog), for the ``with``:
        the file itself where a stall guard polls this progress (:meth:`follow`), else a
        :class:`TrackedFile` that counts its reads (off the main thread, so that a bar still moves)."""
        if not self.polled:
            yield TrackedFile(file, self)
            return
        self.follow(file)
        try:
            yield file
        finally:
            self.poll()  # where the parser raised before closing the file: the offset it reached
            self.follow(None)

    def done(self) -> None:
        """The whole file was read (the bar ends full)."""
        if self._callback is not None:
            self._callback(self.total_bytes, self.total_bytes)


class TrackedFile:
    """A binary file object that tells a :class:`ReadProgress` its offset after every read.

    For parsers that take a file object where no guard polls it (:meth:`ReadProgress.follow`): a
    Python call per read, as much as a small read itself costs. Only what they use is forwarded.
    """

    def __init__(self, raw, progress: ReadProgress) -> None:
        self._raw = raw
        self._progress = progress
        # The offset is counted here: asking the file for it after each of many small reads cost
        # more than the reads.
        self._offset = raw.tell()

    def read(self, size: int = -1) -> bytes:
        data = self._raw.read(size)
        self._offset += len(data)
        self._progress.at(self._offset)
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        self._offset = self._raw.seek(offset, whence)
        return self._offset

    def tell(self) -> int:
        return self._offset

    def close(self) -> None:
        self._raw.close()

    def __getattr__(self, name: str):
        return getattr(self._raw, name)


@contextlib.contextmanager
def stall_guard(progress: ReadProgress, stall_cpu_s: float = STALL_CPU_S) -> Iterator[None]:
    """Raise :class:`ParserStalled` in this thread if ``progress.furthest`` stops growing.

    Stuck means: no new offset while this thread used ``stall_cpu_s`` seconds of CPU (its CPU
    time, not the wall clock, so a loaded machine never trips it). Only in the main thread,
    where signals can interrupt a parser; elsewhere no guard.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return
    last = {"offset": progress.furthest, "cpu": time.thread_time()}

    def check(signum, frame):
        cpu = time.thread_time()  # the handler runs in the main thread: the reader's own CPU time
        if progress.parsed:
            return
        # Between two bytecodes of the reading thread: never inside a call on the followed file.
        progress.poll()
        # A sampled offset finds new highs by chance in a stretch a parser loops over: there,
        # progress is a message's length beyond the last mark.
        if progress.furthest > last["offset"] + (SAMPLED_ADVANCE_BYTES if progress.sampled else 0):
            last["offset"], last["cpu"] = progress.furthest, cpu
        elif cpu - last["cpu"] > stall_cpu_s:
            raise ParserStalled

    previous = signal.signal(signal.SIGALRM, check)
    signal.setitimer(signal.ITIMER_REAL, CHECK_EVERY_S, CHECK_EVERY_S)
    progress.polled = True
    try:
        yield
    finally:
        progress.polled = False
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


#: A whole-file read is done in pieces of at least this many bytes (and one per report step).
READ_PIECE_BYTES = 4096
#: The pieces when no one is told the progress (the stall guard needs none: reading a file into
#: memory cannot stall); 4 KiB calls take three times as long as the reading.
QUIET_PIECE_BYTES = 1 << 20


def read_whole_file(path, progress: ReadProgress | None = None):
    """The file's bytes as a uint8 array, read in pieces that move ``progress`` on.

    For the fast readers, which scan a file held in memory: the bytes read are their progress.
    """
    import numpy as np

    with open(path, "rb") as f:
        size = f.seek(0, 2)
        f.seek(0)
        data = np.empty(size, np.uint8)  # not zeroed: every byte is read into it
        view = memoryview(data)
        step = max(size // REPORT_STEPS, READ_PIECE_BYTES)
        if progress is None or not progress.reporting:
            step = QUIET_PIECE_BYTES
        done = 0
        while done < size:
            got = f.readinto(view[done : done + step])
            if not got:
                break
            done += got
            if progress is not None:
                progress.at(done)
    return data[:done]


_collector_lock = threading.Lock()
_collector_pauses = [0, False]  # reads in progress, whether the collector was on before the first


@contextlib.contextmanager
def collector_paused():
    """The garbage collector off while a fast reader makes thousands of small objects, none
    cyclic (message objects, a channel per parameter): its passes over them, which stay alive,
    cost a tenth to a third of a read. Process-wide, so counted across threads: the first read
    in turns it off, the last one out restores it."""
    with _collector_lock:
        if _collector_pauses[0] == 0:
            _collector_pauses[1] = gc.isenabled()
            gc.disable()
        _collector_pauses[0] += 1
    try:
        yield
    finally:
        with _collector_lock:
            _collector_pauses[0] -= 1
            if _collector_pauses[0] == 0 and _collector_pauses[1]:
                gc.enable()
