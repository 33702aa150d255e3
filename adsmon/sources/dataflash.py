"""ArduPilot dataflash logs (.bin, and text .log) through pymavlink's DFReader.

DFReader indexes the file once and then jumps straight to the message types asked for, so only
those are decoded. It prints about corrupt stretches; that text is captured and counted.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from pymavlink import DFReader

from ..core.recording import ChannelCollector, Recording
from .adapter import DATAFLASH_TYPES, DataflashAdapter
from .errors import SourceError


def read_dataflash(path: str | Path, text: bool = False) -> Recording:
    """Read a dataflash log into channels (binary by default, ``text=True`` for .log)."""
    path = Path(path)
    counts: dict[str, int] = {}
    collector = ChannelCollector()
    adapter = DataflashAdapter(collector, counts)
    chatter = io.StringIO()
    with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
        try:
            reader = DFReader.DFReader_text(str(path)) if text else DFReader.DFReader_binary(str(path))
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
            try:
                adapter.feed(msg)
            except (AttributeError, TypeError, ValueError, KeyError, IndexError):  # a corrupt FMT
                counts["malformed_messages"] = counts.get("malformed_messages", 0) + 1
        with contextlib.suppress(Exception):
            reader.close()
    counts["messages"] = n_messages
    notes = []
    skipped = sum(1 for line in chatter.getvalue().splitlines() if "Skipped" in line or "Failed" in line)
    if skipped:
        counts["corrupt_stretches"] = skipped
        notes.append(f"{skipped} corrupt stretches of the file were skipped")
    return Recording(str(path), "dataflash", collector.channels(), counts, notes)
