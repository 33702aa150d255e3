"""ArduPilot dataflash logs (.bin, and text .log) through pymavlink's DFReader.

DFReader indexes the file once and then jumps straight to the message types asked for, so only
those are decoded. It prints about corrupt stretches (its compiled indexer straight to the process's
stderr, one line per bad byte); that text is captured and counted, never shown.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from pymavlink import DFReader

from ..core.recording import ChannelCollector, Recording
from . import fast_dataflash
from .adapter import DATAFLASH_TYPES, DataflashAdapter
from .errors import SourceError
from .progress import ReadProgress, collector_paused, read_whole_file


@contextlib.contextmanager
def _captured_output() -> Iterator[io.StringIO]:
    """Capture what is printed, by Python code and by compiled code writing to fd 1 and 2."""
    chatter = io.StringIO()
    with tempfile.TemporaryFile(mode="w+b") as sink:
        saved = []
        try:
            for fd in (1, 2):
                with contextlib.suppress(OSError):
                    saved.append((fd, os.dup(fd)))
                    os.dup2(sink.fileno(), fd)
            with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
                yield chatter
        finally:
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            chatter.write(sink.read().decode("utf-8", "replace"))


def _corrupt_lines(chatter: str) -> int:
    return sum(
        1
        for line in chatter.splitlines()
        if "Skipped" in line or "Failed" in line or "bad header" in line or "unknown msg type" in line
    )


def read_dataflash(
    path: str | Path, text: bool = False, tracker: ReadProgress | None = None, fast: bool = True
) -> Recording:
    """Read a dataflash log into channels (binary by default, ``text=True`` for .log).

    ``tracker`` is told the file offset as indexing and reading go (progress bar, stall guard).
    With ``fast`` (the default) a binary log is read by :mod:`adsmon.sources.fast_dataflash`,
    which gives the Recording DFReader gives, many times sooner, or declines the file (then
    DFReader reads it; the module says when).
    """
    path = Path(path)
    if fast and not text:
        try:
            data = read_whole_file(path, tracker)
        except OSError as exc:
            raise SourceError(f"{path}: cannot read: {exc.strerror or exc}") from None
        if tracker is not None:
            # Read; the index and the walk end by construction (each step moves on a byte).
            tracker.parsed = True
        with collector_paused():
            recording = fast_dataflash.read_fast(path, data)
        if recording is not None:
            return recording
        if tracker is not None:
            tracker.parsed = False  # DFReader reads it again, under the guard
    counts: dict[str, int] = {}
    collector = ChannelCollector()
    adapter = DataflashAdapter(collector, counts)
    size = path.stat().st_size

    # Two passes over the file (DFReader's index, then the messages): each is half of the bar.
    def indexed(percent: float) -> None:
        if tracker is not None:
            tracker.at(int(size * percent / 200))

    with _captured_output() as chatter:
        try:
            reader = (
                DFReader.DFReader_text(str(path), progress_callback=indexed)
                if text
                else DFReader.DFReader_binary(str(path), progress_callback=indexed)
            )
        except Exception as exc:  # noqa: BLE001 - DFReader fails in many ways on corrupt files
            raise SourceError(f"{path}: not a readable dataflash log ({type(exc).__name__}: {exc})") from None
        types = set(DATAFLASH_TYPES)
        errors = 0
        n_messages = 0
        while True:
            try:
                msg = reader.recv_match(type=types, strict=True)
            except Exception:  # noqa: BLE001
                counts["parse_errors"] = counts.get("parse_errors", 0) + 1
                errors += 1
                if errors > 1000:
                    break
                continue
            if msg is None:
                break
            errors = 0
            n_messages += 1
            if tracker is not None:
                tracker.at((size + reader.offset) // 2)
            try:
                adapter.feed(msg)
            except (AttributeError, TypeError, ValueError, KeyError, IndexError):  # a corrupt FMT
                counts["malformed_messages"] = counts.get("malformed_messages", 0) + 1
        with contextlib.suppress(Exception):
            reader.close()
    if tracker is not None:
        tracker.parsed = True
    counts["messages"] = n_messages
    notes = []
    skipped = _corrupt_lines(chatter.getvalue())
    if skipped:
        counts["corrupt_stretches"] = skipped
        notes.append(f"{skipped} corrupt stretches of the file were skipped")
    return Recording(str(path), "dataflash", collector.channels(), counts, notes)
