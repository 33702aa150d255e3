"""Sources: read what operators have (logs and live links) into channels; see :func:`read_log`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ..core.recording import Recording
from .errors import SourceError
from .progress import ParserStalled, ProgressCallback, ReadProgress, stall_guard

ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95"
MAVLINK_STX = (0xFE, 0xFD)
#: A ULog header alone is 16 bytes, a tlog entry at least 8 + 8 (time stamp and a MAVLink 1 frame).
MIN_LOG_BYTES = 16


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
    if len(head) < MIN_LOG_BYTES:
        raise SourceError(f"{path}: truncated: {len(head)} bytes, too short for any log")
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


def read_log(
    path: str | Path,
    progress: ProgressCallback | None = None,
    on_part: Callable[[Recording], None] | None = None,
) -> Recording:
    """Read any supported log file into a :class:`~adsmon.core.recording.Recording`.

    Parameters
    ----------
    path : str or Path
        The log (.tlog, dataflash .bin/.log, .ulg: chosen by content).
    progress : callable, optional
        ``progress(bytes_read, total_bytes)`` as reading goes (for a progress bar).
    on_part : callable, optional
        Handed the Recording of what has been read so far, at a few points while the rest is still
        read, by the readers that can (a long .tlog: :func:`~adsmon.sources.mavlink.read_tlog`);
        the Recording returned is the same either way.

    Raises
    ------
    SourceError
        One line: the file cannot be read, or its parser stopped advancing through it (see
        :mod:`adsmon.sources.progress`: a slow parser is never stopped, only a stuck one).
    """
    fmt = detect_format(path)
    tracker = ReadProgress(Path(path).stat().st_size, progress)
    _warm_up(fmt)
    try:
        with stall_guard(tracker):
            recording = _read(path, fmt, tracker, on_part)
    except ParserStalled:
        raise SourceError(
            f"{path}: the {fmt} parser stopped advancing at byte {tracker.furthest} of "
            f"{tracker.total_bytes} (corrupt file?)"
        ) from None
    tracker.done()
    damage = {k: recording.counts.get(k, 0) for k in CORRUPTION_COUNTS if recording.counts.get(k, 0)}
    if damage and not recording.of_kind("imu"):
        said = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in damage.items())
        raise SourceError(f"{path}: corrupt {fmt} file: no IMU data could be read ({said})")
    return recording


#: Counts by which a reader says the file was damaged.
CORRUPTION_COUNTS = ("corrupt_stretches", "bad_data", "parse_errors", "malformed_messages")


def _warm_up(fmt: str) -> None:
    """Load the fast reader's compiled code before the stall guard (a first run compiles it)."""
    if fmt == "tlog":
        from .fast_mavlink import warm_up
    elif fmt == "dataflash":
        from .fast_dataflash import warm_up
    else:
        return
    warm_up()


def _read(
    path: str | Path, fmt: str, tracker: ReadProgress, on_part: Callable[[Recording], None] | None
) -> Recording:
    if fmt == "ulog":
        from .ulog import read_ulog

        return read_ulog(path, tracker)
    if fmt.startswith("dataflash"):
        from .dataflash import read_dataflash

        return read_dataflash(path, text=fmt == "dataflash-text", tracker=tracker)
    from .mavlink import read_tlog

    return read_tlog(path, tracker, on_part=on_part)


__all__ = ["SourceError", "detect_format", "read_log", "Recording"]
