"""PX4 ULog files through pyulog; only the topics the adapter needs are decoded."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from pyulog import ULog

from ..core.recording import Recording
from .adapter import ULOG_TOPICS, ulog_channels
from .errors import SourceError
from .progress import ReadProgress


def read_ulog(path: str | Path, tracker: ReadProgress | None = None) -> Recording:
    """Read a ULog file into channels; ``tracker`` follows the file offset (progress, stall guard)."""
    path = Path(path)
    chatter = io.StringIO()
    try:
        raw = path.open("rb")
    except OSError as exc:
        raise SourceError(f"{path}: cannot read: {exc.strerror}") from None
    # pyulog reads a message at a time: the tracker says how to follow it.
    source = tracker.reading(raw) if tracker is not None else contextlib.nullcontext(raw)
    try:
        with source as parsed, contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            ulog = ULog(parsed, message_name_filter_list=list(ULOG_TOPICS), disable_str_exceptions=True)
    except Exception as exc:  # noqa: BLE001 - pyulog fails in many ways on corrupt files
        raise SourceError(f"{path}: not a readable ULog file ({type(exc).__name__}: {exc})") from None
    finally:
        raw.close()
    if tracker is not None:
        tracker.parsed = True
    topics = [(d.name, d.multi_id, d.data) for d in ulog.data_list]
    counts = {"messages": int(sum(len(d.get("timestamp", ())) for _, _, d in topics))}
    notes = []
    if ulog.file_corruption:
        counts["corrupt_stretches"] = 1
        notes.append("pyulog reports corrupt data in the file (skipped)")
    try:
        channels = ulog_channels(topics, ulog.initial_parameters)
    except KeyError as exc:
        raise SourceError(f"{path}: a ULog topic lacks the field {exc}") from None
    return Recording(str(path), "ulog", channels, counts, notes)
