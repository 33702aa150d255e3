"""Sources: read what operators have (logs and live links) into channels; see :func:`read_log`."""

from __future__ import annotations

import contextlib
import signal
import threading
from pathlib import Path

from ..core.recording import Recording
from .errors import SourceError

ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95"
MAVLINK_STX = (0xFE, 0xFD)


def detect_format(path: str | Path) -> str:
    """``tlog``, ``dataflash``, ``dataflash-text`` or ``ulog``, by content first, then by name.

    Raises
    ------
    SourceError
        Missing, empty, unreadable, or not a log adsmon knows.
    """
    path = Path(path)
    if not path.exists():
        raise SourceError(f"{path}: no such file")
    if path.is_dir():
        raise SourceError(f"{path}: is a folder, not a log")
    try:
        with path.open("rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise SourceError(f"{path}: cannot read: {exc.strerror}") from None
    if not head:
        raise SourceError(f"{path}: empty file")
    if head.startswith(ULOG_MAGIC[:4]):
        return "ulog"
    if head.startswith(DATAFLASH_HEAD):
        return "dataflash"
    if head.startswith(b"FMT,") or head.lstrip().startswith(b"FMT,"):
        return "dataflash-text"
    if len(head) > 8 and head[8] in MAVLINK_STX:
        return "tlog"
    suffix = path.suffix.lower()
    by_name = {".tlog": "tlog", ".bin": "dataflash", ".ulg": "ulog"}
    if suffix in by_name:
        return by_name[suffix]
    raise SourceError(f"{path}: not a log adsmon can read (tlog, dataflash .bin/.log, ULog .ulg)")


#: Parsing budget: a parser stuck on a corrupt file (seen with pyulog on bit-flipped headers) is
#: stopped after this many seconds plus SECONDS_PER_MB per megabyte of file.
BASE_SECONDS = 5.0
SECONDS_PER_MB = 2.0


class _Timeout(BaseException):  # not an Exception: parsers that catch those must not swallow it
    pass


@contextlib.contextmanager
def _deadline(seconds: float):
    """Raise _Timeout in the main thread after ``seconds`` (elsewhere: no limit, no signals)."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    def expire(signum, frame):
        raise _Timeout

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def read_log(path: str | Path) -> Recording:
    """Read any supported log file into a :class:`~adsmon.core.recording.Recording`.

    Raises
    ------
    SourceError
        One line: the file cannot be read, or its parser did not finish in the time budget.
    """
    fmt = detect_format(path)
    budget = BASE_SECONDS + SECONDS_PER_MB * Path(path).stat().st_size / 1e6
    try:
        with _deadline(budget):
            return _read(path, fmt)
    except _Timeout:
        raise SourceError(
            f"{path}: the {fmt} parser did not finish in {budget:.0f} s (corrupt file?)"
        ) from None


def _read(path: str | Path, fmt: str) -> Recording:
    if fmt == "ulog":
        from .ulog import read_ulog

        return read_ulog(path)
    if fmt.startswith("dataflash"):
        from .dataflash import read_dataflash

        return read_dataflash(path, text=fmt == "dataflash-text")
    from .mavlink import read_tlog

    return read_tlog(path)


__all__ = ["SourceError", "detect_format", "read_log", "Recording"]
