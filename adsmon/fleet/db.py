"""The fleet database (SQLite): one row per analysed log, per event, per isolation stretch.

Written only by the process that runs the fleet (the client, never a worker), one transaction per
log. Several fleet runs may write the same file at once (separate processes): WAL mode lets
readers go on while one writes, writers wait for each other (``BEGIN IMMEDIATE`` with a busy
timeout), and a log is stored once per (file digest, configuration digest) whoever got there first.

A log is keyed by the SHA-256 of its bytes and the SHA-256 of the configuration it was analysed
with (:func:`configuration_digest`): a re-run skips the logs already analysed so, and a nightly
run costs only the new ones. A log's digest is remembered with its name, size and modification
time, so that an unchanged file is not read again to be recognised.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import sqlite3
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from .. import __version__
from ..core.assemble import AssemblyOptions
from ..core.config import EngineConfig
from ..service import Injection
from .tasks import LogOutcome, is_url

#: How long a writer waits for another one to finish its transaction, s.
BUSY_TIMEOUT_S = 120.0
SCHEMA_VERSION = 1

SCHEMA = """
CREATE TABLE IF NOT EXISTS logs (
    id INTEGER PRIMARY KEY,
    source TEXT NOT NULL,
    file_sha256 TEXT NOT NULL,
    config_sha256 TEXT NOT NULL,
    analysed_at TEXT NOT NULL,          -- UTC, ISO 8601
    log_modified_at TEXT,               -- the log file's modification time, UTC, ISO 8601
    vehicle TEXT,                       -- the name of the folder the log is in
    system_id INTEGER,                  -- MAVLink system id (messages, SYSID_THISMAV, MAV_SYS_ID)
    t_first REAL,                       -- first and last IMU step, s on the vehicle's clock
    t_last REAL,
    seconds REAL,
    steps INTEGER,
    model TEXT,
    probes TEXT,                        -- JSON: variable -> probe labels
    imu INTEGER, air INTEGER, attitude INTEGER, rejected INTEGER, gaps INTEGER,
    dropped INTEGER,                    -- every sample dropped, all reasons together
    counts TEXT,                        -- JSON: the report's counts, every reason
    injected INTEGER NOT NULL DEFAULT 0,
    error TEXT,                         -- a bad log: why (no report)
    UNIQUE (file_sha256, config_sha256)
);
CREATE TABLE IF NOT EXISTS events (
    log_id INTEGER NOT NULL REFERENCES logs(id) ON DELETE CASCADE,
    t REAL, kind TEXT NOT NULL, variable TEXT, probe INTEGER, detail TEXT,
    mse REAL, threshold REAL, session INTEGER
);
CREATE TABLE IF NOT EXISTS isolations (
    log_id INTEGER NOT NULL REFERENCES logs(id) ON DELETE CASCADE,
    variable TEXT NOT NULL, probe INTEGER NOT NULL, t_from REAL, t_to REAL, seconds REAL, session INTEGER
);
CREATE TABLE IF NOT EXISTS files (
    source TEXT PRIMARY KEY, size INTEGER NOT NULL, modified REAL, file_sha256 TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE INDEX IF NOT EXISTS events_log ON events(log_id);
CREATE INDEX IF NOT EXISTS isolations_log ON isolations(log_id);
"""


class FleetDatabaseError(Exception):
    """The database file cannot be used (``str(error)`` is one line naming it)."""


def configuration_digest(
    config: EngineConfig | None, options: AssemblyOptions | None, injection: Injection | None
) -> str:
    """SHA-256 of everything that decides a log's report besides its bytes: the engine
    configuration, the assembly options, the injection (a TOML scenario by its content) and the
    adsmon version."""
    scenario = None
    if injection is not None:
        path = Path(injection.scenario)
        scenario = path.read_bytes().hex() if path.is_file() else injection.scenario
    doc = {
        "adsmon": __version__,
        "config": dataclasses.asdict(config or EngineConfig()),
        "options": dataclasses.asdict(options or AssemblyOptions()),
        "injection": None if injection is None else {**dataclasses.asdict(injection), "scenario": scenario},
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _utc(seconds: float | None) -> str | None:
    if seconds is None:
        return None
    return datetime.fromtimestamp(seconds, timezone.utc).isoformat(timespec="seconds")


def vehicle_of(source: str) -> str:
    """The vehicle a log belongs to: the name of the folder it is in (``FLEET/VEHICLE/LOG``)."""
    # The folder as named, not a link's target: a fleet may be folders of links into an archive.
    path = source.split("://", 1)[1] if is_url(source) else os.path.abspath(source)
    return Path(path).parent.name or "-"


@dataclass(frozen=True)
class VehicleProbe:
    """One line of :meth:`FleetDatabase.summary`: a vehicle, and one of its probes' isolations
    (``variable`` and ``probe`` None for a vehicle none of whose probes was isolated)."""

    vehicle: str
    system_id: int | None
    logs: int
    flight_hours: float
    variable: str | None
    probe: int | None
    isolations: int
    logs_with_isolation: int
    isolated_s: float
    last_log_at: str | None


class FleetDatabase:
    """The fleet database at ``path`` (created if missing).

    Raises
    ------
    FleetDatabaseError
        The file is not a SQLite database, or cannot be opened or written (one line).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise FleetDatabaseError(f"--db {path}: is a folder; give a file name")
        try:
            self._db = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
            self._db.execute("PRAGMA foreign_keys = ON")
            if self._db.execute("PRAGMA journal_mode = WAL").fetchone()[0].lower() != "wal":
                raise FleetDatabaseError(f"--db {path}: cannot use write-ahead logging there")
            with self._transaction():
                for statement in SCHEMA.split(";"):
                    if statement.strip():
                        self._db.execute(statement)
                self._db.execute(
                    "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
                )
            version = self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            raise FleetDatabaseError(f"--db {path}: {exc}") from None
        if int(version) != SCHEMA_VERSION:
            raise FleetDatabaseError(
                f"--db {path}: schema version {version}, this adsmon knows {SCHEMA_VERSION}"
            )

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> FleetDatabase:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    class _Tx:
        def __init__(self, db: sqlite3.Connection) -> None:
            self.db = db

        def __enter__(self) -> sqlite3.Connection:
            self.db.execute("BEGIN IMMEDIATE")  # the write lock now, waiting up to the busy timeout
            return self.db

        def __exit__(self, kind, *_) -> None:
            self.db.execute("COMMIT" if kind is None else "ROLLBACK")

    def _transaction(self) -> FleetDatabase._Tx:
        return FleetDatabase._Tx(self._db)

    # -- recognising logs ------------------------------------------------------------------------
    def known_digest(self, source: str, size: int, modified: float | None) -> str | None:
        """The digest remembered for this file name, size and modification time (or None)."""
        row = self._db.execute(
            "SELECT file_sha256 FROM files WHERE source = ? AND size = ? AND modified IS ?",
            (source, size, modified),
        ).fetchone()
        return row[0] if row else None

    def remember_digest(self, source: str, size: int, modified: float | None, digest: str) -> None:
        with self._transaction() as db:
            db.execute("INSERT OR REPLACE INTO files VALUES (?, ?, ?, ?)", (source, size, modified, digest))

    def analysed(self, digest: str, config_digest: str) -> bool:
        """Whether this file was analysed with this configuration (a report or a bad log)."""
        row = self._db.execute(
            "SELECT 1 FROM logs WHERE file_sha256 = ? AND config_sha256 = ?", (digest, config_digest)
        ).fetchone()
        return row is not None

    # -- writing ---------------------------------------------------------------------------------
    def record(self, outcome: LogOutcome, digest: str, config_digest: str, modified: float | None) -> bool:
        """Store one log's outcome in one transaction; False if it was already there (another run
        stored it first). A timeout or a crash is not stored: it is tried again next time."""
        if outcome.report is None and outcome.failure != "bad_log":
            return False
        report = outcome.report or {}
        t = report.get("time", {})
        counts = report.get("counts", {})
        first, last = t.get("first"), t.get("last")
        seconds = t.get("seconds", (last - first) if first is not None and last is not None else None)
        row = {
            "source": outcome.source,
            "file_sha256": digest,
            "config_sha256": config_digest,
            "analysed_at": _utc(time.time()),
            "log_modified_at": _utc(modified),
            "vehicle": vehicle_of(outcome.source),
            "system_id": (report.get("vehicle") or {}).get("system_id"),
            "t_first": first,
            "t_last": last,
            "seconds": seconds,
            "steps": t.get("steps"),
            "model": report.get("model"),
            "probes": json.dumps(report["probes"]) if "probes" in report else None,
            **{k: counts.get(k) for k in ("imu", "air", "attitude", "rejected", "gaps")},
            "dropped": sum(v for k, v in counts.items() if k.startswith("dropped_")) if counts else None,
            "counts": json.dumps(counts) if counts else None,
            "injected": int("injected" in report),
            "error": outcome.error,
        }
        with self._transaction() as db:
            cursor = db.execute(
                f"INSERT OR IGNORE INTO logs ({', '.join(row)}) VALUES ({', '.join('?' * len(row))})",
                tuple(row.values()),
            )
            if not cursor.rowcount:
                return False
            log_id = cursor.lastrowid
            db.executemany(
                "INSERT INTO events VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [
                    (
                        log_id,
                        e.get("t"),
                        e["kind"],
                        e.get("variable"),
                        e.get("probe"),
                        e.get("detail"),
                        e.get("mse"),
                        e.get("threshold"),
                        e.get("session"),
                    )
                    for e in report.get("events", [])
                ],
            )
            db.executemany(
                "INSERT INTO isolations VALUES (?, ?, ?, ?, ?, ?, ?)",
                [
                    (log_id, i["variable"], i["probe"], i["from"], i["to"], i["seconds"], i.get("session"))
                    for i in report.get("isolations", [])
                ],
            )
        return True

    # -- reading ---------------------------------------------------------------------------------
    def count(self, table: str) -> int:
        if table not in ("logs", "events", "isolations", "files"):
            raise ValueError(table)
        return self._db.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]

    def summary(self, days: float | None = None) -> list[VehicleProbe]:
        """Per vehicle, which probe was isolated how often: over the logs whose file is dated within
        the last ``days`` (all when None), each file counted once (its latest analysis), logs with
        injected faults left out."""
        since = _utc(time.time() - days * 86400.0) if days is not None else ""
        latest = """
            SELECT * FROM logs l
            WHERE l.error IS NULL AND l.injected = 0 AND COALESCE(l.log_modified_at, l.analysed_at) >= ?
              AND l.id = (SELECT MAX(m.id) FROM logs m
                          WHERE m.file_sha256 = l.file_sha256 AND m.error IS NULL AND m.injected = 0)
        """
        vehicles = self._db.execute(
            f"SELECT vehicle, system_id, COUNT(*), COALESCE(SUM(seconds), 0) / 3600.0 "
            f"FROM ({latest}) GROUP BY vehicle, system_id ORDER BY vehicle, system_id",
            (since,),
        ).fetchall()
        probes = self._db.execute(
            f"""SELECT v.vehicle, v.system_id, i.variable, i.probe, COUNT(*), COUNT(DISTINCT v.id),
                       COALESCE(SUM(i.seconds), 0), MAX(COALESCE(v.log_modified_at, v.analysed_at))
                FROM ({latest}) v JOIN isolations i ON i.log_id = v.id
                GROUP BY v.vehicle, v.system_id, i.variable, i.probe""",
            (since,),
        ).fetchall()
        by_vehicle: dict[tuple, list] = {}
        for vehicle, system_id, variable, probe, n, logs, seconds, last in probes:
            by_vehicle.setdefault((vehicle, system_id), []).append((variable, probe, n, logs, seconds, last))
        order = {"tas": 0, "alpha": 1, "beta": 2}
        out = []
        for vehicle, system_id, logs, hours in vehicles:
            isolated = sorted(
                by_vehicle.get((vehicle, system_id), []), key=lambda r: (order.get(r[0], 9), r[1])
            )
            for variable, probe, n, with_isolation, seconds, last in isolated or [
                (None, None, 0, 0, 0.0, None)
            ]:
                out.append(
                    VehicleProbe(
                        vehicle, system_id, logs, hours, variable, probe, n, with_isolation, seconds, last
                    )
                )
        return out


def summary_lines(rows: list[VehicleProbe]) -> Iterator[str]:
    """The summary as a table for the terminal."""
    yield (
        f"{'vehicle':<24} {'sysid':>5} {'logs':>5} {'hours':>7}  {'probe':<8} {'isolations':>10} "
        f"{'in logs':>7} {'isolated s':>10}  last"
    )
    for r in rows:
        probe = f"{r.variable}{r.probe}" if r.variable else "none"
        sysid = "-" if r.system_id is None else str(r.system_id)
        yield (
            f"{r.vehicle[:24]:<24} {sysid:>5} {r.logs:>5} {r.flight_hours:>7.2f}  {probe:<8} "
            f"{r.isolations:>10} {r.logs_with_isolation:>7} {r.isolated_s:>10.1f}  {r.last_log_at or '-'}"
        )


def write_summary_csv(rows: list[VehicleProbe], path: str | Path) -> None:
    """The summary as CSV, one line per vehicle and isolated probe (a header first)."""
    fields = [f.name for f in dataclasses.fields(VehicleProbe)]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(fields)
        for row in rows:
            rounded = dataclasses.replace(
                row, flight_hours=round(row.flight_hours, 4), isolated_s=round(row.isolated_s, 1)
            )
            writer.writerow(["" if getattr(rounded, k) is None else getattr(rounded, k) for k in fields])
