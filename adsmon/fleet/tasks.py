"""One log, one task: what a fleet run sends to a worker and what comes back (no dask here).

A log is a local path or an fsspec URL (``s3://bucket/flight.tlog``, ``file:///data/x.bin``): the
worker opens it itself. A URL is copied to a temporary file on the worker (the readers need a
file), analysed, and the report names the URL. fsspec comes with dask; a protocol's own package
(s3fs for ``s3://``) need not be installed where it is not used: a missing one is one line.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..core.assemble import AssemblyOptions
from ..core.config import EngineConfig
from ..service import LOG_SUFFIXES, Injection, analyze_log, find_logs
from ..sinks.report import write_report_file
from ..sources import SourceError

#: Bytes read at a time when hashing or copying a log.
BLOCK_BYTES = 1 << 20


class ClusterError(Exception):
    """The Dask cluster cannot be used (``str(error)`` is one line)."""


@dataclass(frozen=True)
class LogJob:
    """What a worker needs to analyse one log: where it is and how to analyse it."""

    source: str
    config: EngineConfig | None = None
    options: AssemblyOptions | None = None
    injection: Injection | None = None


@dataclass(frozen=True)
class LogOutcome:
    """One log's result: its report, or a one-line error and why (``failure``).

    ``failure`` is ``bad_log`` (the log cannot be read or monitored: the same again next time),
    ``timeout`` (its task ran longer than the task timeout) or ``crash`` (the worker running it
    died each time it was tried); None when the report is there.
    """

    source: str
    report: dict | None = None
    error: str | None = None
    failure: str | None = None

    def as_tuple(self) -> tuple[str, dict | None, str | None]:
        """``(source, report or None, error or None)``, as :func:`adsmon.service.analyze_many` gives."""
        return self.source, self.report, self.error


def is_url(source: str) -> bool:
    """Whether ``source`` names a protocol (``s3://...``, ``file://...``) rather than a local path."""
    protocol, sep, _ = str(source).partition("://")
    return bool(sep) and protocol.isidentifier()


def filesystem(url: str):
    """The fsspec filesystem of a URL and the path inside it.

    Raises
    ------
    SourceError
        The protocol is unknown, or its package is not installed (one line saying which).
    """
    import fsspec

    protocol = url.split("://", 1)[0]
    try:
        cls = fsspec.get_filesystem_class(protocol)
    except ImportError as exc:
        raise SourceError(
            f"{url}: the {protocol}:// protocol needs a package that is not installed ({exc})"
        ) from None
    except ValueError:
        raise SourceError(f"{url}: unknown protocol {protocol}:// (fsspec knows none by that name)") from None
    return cls(), cls._strip_protocol(url)


def find_sources(sources: list[str]) -> list[str]:
    """Local files and folders as :func:`adsmon.service.find_logs` expands them, and URLs, a URL of a
    folder (or prefix) expanded to the logs it holds (by suffix), sorted.

    Raises
    ------
    SourceError
        A folder holds no log, a URL names nothing, or its protocol cannot be used here.
    """
    out: list[str] = []
    for source in map(str, sources):
        if not is_url(source):
            out += [str(p) for p in find_logs([source])]
            continue
        fs, path = filesystem(source)
        try:
            if fs.isdir(path):
                found = sorted(
                    p for p in fs.find(path, maxdepth=1) if p.lower().endswith(LOG_SUFFIXES) and fs.isfile(p)
                )
                if not found:
                    raise SourceError(f"{source}: no logs there ({', '.join(LOG_SUFFIXES)})")
                out += [fs.unstrip_protocol(p) for p in found]
            elif fs.exists(path):
                out.append(source)
            else:
                raise SourceError(f"{source}: no such file")
        except (OSError, ValueError) as exc:  # a store's own errors (permissions, no such bucket)
            raise SourceError(f"{source}: cannot list it ({exc})") from None
    return out


@contextlib.contextmanager
def local_file(source: str) -> Iterator[Path]:
    """A local path holding the log's bytes: the path itself, or a temporary copy of a URL's."""
    if not is_url(source):
        yield Path(source)
        return
    fs, path = filesystem(source)
    protocols = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
    if "file" in protocols:
        yield Path(path)  # a local file named by URL: no copy
        return
    suffix = Path(path).suffix
    with tempfile.TemporaryDirectory(prefix="adsmon-") as folder:
        copy = Path(folder) / f"log{suffix}"
        try:
            with fs.open(path, "rb") as remote, open(copy, "wb") as local:
                shutil.copyfileobj(remote, local, BLOCK_BYTES)
        except (OSError, ValueError) as exc:
            raise SourceError(f"{source}: cannot read it ({exc})") from None
        yield copy


def file_digest(source: str) -> str:
    """SHA-256 of a log's bytes (hex): the same file under any name or URL has the same digest."""
    digest = hashlib.sha256()
    try:
        if is_url(source):
            fs, path = filesystem(source)
            opened = fs.open(path, "rb")
        else:
            opened = open(source, "rb")  # noqa: SIM115 - closed by the with below
        with opened as f:
            while block := f.read(BLOCK_BYTES):
                digest.update(block)
    except (OSError, ValueError) as exc:
        raise SourceError(f"{source}: cannot read it ({exc})") from None
    return digest.hexdigest()


def file_stamp(source: str) -> tuple[int, float | None]:
    """The log's size in bytes and modification time (Unix seconds; None where the store gives none)."""
    try:
        if not is_url(source):
            st = os.stat(source)
            return st.st_size, st.st_mtime
        fs, path = filesystem(source)
        info = fs.info(path)
    except (OSError, ValueError) as exc:
        raise SourceError(f"{source}: cannot read it ({exc})") from None
    modified = info.get("mtime", info.get("LastModified"))
    if hasattr(modified, "timestamp"):
        modified = modified.timestamp()
    return int(info.get("size") or 0), float(modified) if modified is not None else None


def analyze_job(job: LogJob) -> LogOutcome:
    """Analyse one log on this machine; a log that cannot be read or monitored is a ``bad_log``
    outcome. Any other exception is a bug and propagates."""
    from ..service import _user_errors

    try:
        with local_file(job.source) as path:
            # Every core already has a log of its own: no second thread per log.
            report = analyze_log(path, job.config, job.options, job.injection, filter_while_reading=False)
            if str(path) != job.source:
                report["source"] = job.source
        return LogOutcome(job.source, report)
    except _user_errors() as exc:  # anything else is a bug: it must show, not pass for bad input
        return LogOutcome(job.source, error=str(exc), failure="bad_log")


def report_name(source: str) -> str:
    """The file name of a log's report in a fleet's report folder."""
    return f"{Path(source.split('://', 1)[-1]).stem}.report.json"


def write_report(report: dict, folder: str | Path) -> Path:
    """Write a fleet log's report into ``folder`` (atomically: a temporary file, then a rename)."""
    target = Path(folder) / report_name(report["source"])
    write_report_file(report, target)
    return target
