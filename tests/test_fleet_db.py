"""The fleet database: real SQLite files, real logs, real concurrent processes."""

from __future__ import annotations

import csv
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time

from click.testing import CliRunner

from adsmon.cli import main as adsmon
from adsmon.core.config import EngineConfig
from adsmon.fleet.db import FleetDatabase, configuration_digest
from adsmon.fleet.tasks import LogOutcome
from adsmon.service import Injection

from .conftest import ROOT
from .test_cli_inputs import one_line_exit_2

LOGS = ROOT / "logs"
ADSMON = [sys.executable, "-m", "adsmon"]
SAMPLES = ["b747_table1-1.tlog", "b747_table1-2.tlog", "b747_pitch_nofault.tlog"]


def analyze(*args):
    result = CliRunner().invoke(adsmon, ["analyze", *map(str, args)])
    assert result.exit_code == 0, result.output
    return result.output


def rows(db, sql):
    with sqlite3.connect(db) as c:
        return c.execute(sql).fetchall()


def test_a_rerun_costs_only_the_new_logs(tmp_path):
    db = tmp_path / "fleet.sqlite"
    first = analyze(*(LOGS / n for n in SAMPLES[:2]), "--db", db)
    assert "skipped" not in first
    again = analyze(*(LOGS / n for n in SAMPLES), "--db", db, "--report", tmp_path / "r")
    assert again.splitlines()[0].startswith("skipped 2 of 3 logs: already in")
    assert [p.name for p in (tmp_path / "r").iterdir()] == ["b747_pitch_nofault.report.json"]
    report = json.loads((tmp_path / "r" / "b747_pitch_nofault.report.json").read_text())
    (log,) = rows(db, "SELECT * FROM logs WHERE source LIKE '%nofault%'")
    names = [r[1] for r in rows(db, "PRAGMA table_info(logs)")]
    log = dict(zip(names, log))
    assert (log["t_first"], log["t_last"], log["steps"]) == (
        report["time"]["first"],
        report["time"]["last"],
        report["time"]["steps"],
    )
    assert (log["system_id"], log["model"], log["imu"], log["vehicle"]) == (1, report["model"], 3000, "logs")
    assert json.loads(log["probes"]) == report["probes"]
    events = rows(
        db, f"SELECT kind, t, variable, probe FROM events WHERE log_id = {log['id']} ORDER BY rowid"
    )
    assert events == [(e["kind"], e["t"], e.get("variable"), e.get("probe")) for e in report["events"]]
    # Another configuration is another analysis: nothing skipped.
    injected = analyze(LOGS / SAMPLES[0], LOGS / SAMPLES[1], "--db", db, "--inject", "table1-3")
    assert "skipped" not in injected
    assert rows(db, "SELECT COUNT(*), SUM(injected) FROM logs") == [(5, 2)]
    assert rows(db, "SELECT COUNT(*) FROM isolations JOIN logs ON logs.id = log_id WHERE injected = 0") == [
        (2 + 2 + 0,)
    ]


def test_the_configuration_digest_follows_what_changes_a_report(tmp_path):
    base = configuration_digest(None, None, None)
    assert base == configuration_digest(EngineConfig(), None, None)
    assert base != configuration_digest(EngineConfig(settle_s=5.0), None, None)
    assert base != configuration_digest(None, None, Injection("table1-1"))
    scenario = tmp_path / "s.toml"
    scenario.write_text('[[fault]]\nvariable = "tas"\n')
    before = configuration_digest(None, None, Injection(str(scenario)))
    scenario.write_text('[[fault]]\nvariable = "beta"\n')
    assert configuration_digest(None, None, Injection(str(scenario))) != before  # by its content


def test_fleet_summary_per_vehicle_and_probe_over_the_last_days(tmp_path):
    fleet = tmp_path / "fleet"
    for vehicle, names in (("VH-A", SAMPLES[:1]), ("VH-B", SAMPLES[1:])):
        (fleet / vehicle).mkdir(parents=True)
        for name in names:
            shutil.copy(LOGS / name, fleet / vehicle / name)
    old = time.time() - 40 * 86400
    os.utime(fleet / "VH-B" / "b747_table1-2.tlog", (old, old))  # flown 40 days ago
    db = tmp_path / "fleet.sqlite"
    analyze(fleet / "VH-A", fleet / "VH-B", "--db", db)

    every = CliRunner().invoke(adsmon, ["fleet", "summary", "--db", str(db)])
    assert every.exit_code == 0, every.output
    lines = every.output.splitlines()
    assert lines[0].split()[:4] == ["vehicle", "sysid", "logs", "hours"]
    probes = sorted((line.split()[0], line.split()[4], line.split()[5]) for line in lines[1:])
    assert probes == [
        ("VH-A", "alpha1", "1"),
        ("VH-A", "alpha2", "1"),
        ("VH-B", "beta1", "1"),
        ("VH-B", "beta2", "1"),
    ]
    out = tmp_path / "probes.csv"
    recent = CliRunner().invoke(
        adsmon, ["fleet", "summary", "--db", str(db), "--days", "30", "--csv", str(out)]
    )
    assert recent.exit_code == 0, recent.output
    table = list(csv.DictReader(out.open()))
    assert [(r["vehicle"], r["variable"], r["probe"], r["logs"]) for r in table] == [
        ("VH-A", "alpha", "1", "1"),
        ("VH-A", "alpha", "2", "1"),
        ("VH-B", "", "", "1"),  # its faulty flight is older than 30 days: no probe isolated since
    ]
    assert float(table[0]["isolated_s"]) > 0 and table[0]["system_id"] == "1"


def test_bad_databases_are_one_line(tmp_path):
    (tmp_path / "folder").mkdir()
    not_sqlite = tmp_path / "notes.sqlite"
    not_sqlite.write_text("not a database, just text that is long enough to be read as a header" * 20)
    sample = str(LOGS / SAMPLES[0])
    one_line_exit_2(CliRunner().invoke(adsmon, ["analyze", sample, "--db", str(tmp_path / "folder")]), "--db")
    one_line_exit_2(
        CliRunner().invoke(adsmon, ["analyze", sample, "--db", str(not_sqlite)]), "not a database"
    )
    missing = CliRunner().invoke(adsmon, ["fleet", "summary", "--db", str(tmp_path / "none.sqlite")])
    one_line_exit_2(missing, "no such database")
    assert not (tmp_path / "none.sqlite").exists()


WRITER = """
import json, sys
from adsmon.fleet.db import FleetDatabase
from adsmon.fleet.tasks import LogOutcome
db_path, report_path, me = sys.argv[1], sys.argv[2], int(sys.argv[3])
report = json.loads(open(report_path).read())
with FleetDatabase(db_path) as db:
    for i in range(40):
        # Half the files are every writer's (as when two runs pick up the same new logs).
        digest = f"shared-{i}" if i % 2 else f"writer{me}-{i}"
        db.record(LogOutcome(f"vehicle{me}/log{i}.tlog", report), digest, "config", None)
"""


def test_concurrent_fleet_runs_never_corrupt_the_database(tmp_path):
    """Separate processes writing at once: every transaction whole, each (file, configuration) once."""
    db = tmp_path / "fleet.sqlite"
    report = tmp_path / "report.json"
    analyze(LOGS / SAMPLES[0], "--report", report)
    events = len(json.loads(report.read_text())["events"])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    writers = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, str(db), str(report), str(n)], env=env, stderr=subprocess.PIPE
        )
        for n in range(4)
    ]
    # Meanwhile two real fleet runs on the same logs, into the same file.
    runs = [
        subprocess.Popen(
            [*ADSMON, "analyze", *(str(LOGS / n) for n in SAMPLES), "--db", str(db)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        for _ in range(2)
    ]
    for p in writers + runs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()
    assert rows(db, "PRAGMA integrity_check") == [("ok",)]
    assert rows(db, "SELECT COUNT(*) FROM logs WHERE config_sha256 = 'config'") == [(4 * 20 + 20,)]
    assert rows(db, "SELECT COUNT(*) FROM logs WHERE config_sha256 != 'config'") == [(3,)]
    per_log = rows(
        db,
        "SELECT COUNT(*) FROM events WHERE log_id IN (SELECT id FROM logs WHERE config_sha256 = 'config') "
        "GROUP BY log_id",
    )
    assert {n for (n,) in per_log} == {events} and len(per_log) == 100
    with FleetDatabase(db) as fleet:  # what a crashed or hung log leaves: nothing, it is tried again
        assert not fleet.record(LogOutcome("x.tlog", error="timed out", failure="timeout"), "d", "c", None)
        assert fleet.count("logs") == 103
