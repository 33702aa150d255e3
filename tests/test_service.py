"""The product end to end: adsmon analyze / inspect / run, reports, .rrd read back with Rerun's CLI."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from pymavlink import mavutil

from adsmon.cli import main as cli
from adsmon.service import Injection, analyze_log

from .conftest import ROOT
from .replay import free_udp_port, send_udp, tlog_packets
from .test_live_session import offline_report

LOGS = ROOT / "logs"
ADSMON = [sys.executable, "-m", "adsmon"]
RERUN = str(Path(sys.executable).with_name("rerun"))


def manifest_probes(log: Path) -> set[tuple[str, int]]:
    doc = json.loads(log.with_suffix("").with_suffix(".faults.json").read_text())
    return {(f["variable"], f["probe"]) for f in doc["faults"]}


@pytest.mark.parametrize("log", sorted(LOGS.glob("*.tlog")), ids=lambda p: p.stem)
def test_analyze_isolates_exactly_what_the_manifest_says(log):
    report = analyze_log(log)
    isolated = {(e["variable"], e["probe"]) for e in report["events"] if e["kind"] == "isolated"}
    assert isolated == manifest_probes(log)
    first = json.loads(log.with_suffix("").with_suffix(".faults.json").read_text())["faults"]
    for e in report["events"]:
        if e["kind"] == "isolated":  # no isolation before its fault began
            assert e["t"] >= min(
                f["t_start"] for f in first if (f["variable"], f["probe"]) == (e["variable"], e["probe"])
            )


def test_analyze_command_writes_report_csv_and_rrd(tmp_path):
    log = LOGS / "b747_table1-2.tlog"
    rrd, rep, csv = tmp_path / "r.rrd", tmp_path / "r.json", tmp_path / "r.csv"
    result = CliRunner().invoke(
        cli, ["analyze", str(log), "--save", str(rrd), "--report", str(rep), "--csv", str(csv)]
    )
    assert result.exit_code == 0, result.output
    assert "beta probe 1: isolated at 120.1" in result.output
    report = json.loads(rep.read_text())
    assert set(report) >= {"source", "config", "counts", "events"}
    assert report["config"]["window"] == {"tas": 50, "alpha": 50, "beta": 50}
    assert {"imu", "air", "attitude", "rejected", "gaps"} <= set(report["counts"])
    assert report["counts"]["imu"] == 3000 and report["counts"]["air"] == 9 * 1500
    rows = csv.read_text().splitlines()
    assert len(rows) == 3001 and rows[0].startswith("t_s,tas_est_m_s,alpha_est_deg")
    assert "beta1_isolated" in rows[0]
    entities = rrd_rows(rrd)
    for var in ("tas", "alpha", "beta"):
        assert entities[f"/{var}/estimate"] == 3000
        # At the probe's readings from the monitored phase on (1 s hold).
        assert 1450 <= entities[f"/mse/{var}/probe1"] <= 1500
        for p in (1, 2, 3):
            assert entities[f"/{var}/probe{p}"] == 1500  # air data at 25 Hz
            assert 550 <= entities[f"/noise/{var}/probe{p}"] <= 601  # the slow series at 10 Hz (60 s)
        assert entities[f"/bars/{var}"] > 100
    assert 550 <= entities["/bias/accel/x"] <= 601 and 550 <= entities["/bias/gyro/r"] <= 601
    assert 0 < entities["/beta/isolated/probe1"] < 1500 and "/beta/isolated/probe3" not in entities
    assert entities["/events"] == len(report["events"])  # monitoring started, the isolations


def test_snapshots_take_the_first_sample_of_each_interval_whatever_the_chunks():
    from adsmon.sinks.rerun import _snapshot_marks

    t = np.arange(0.0, 10.0, 0.01)
    whole = t[_snapshot_marks(t, -np.inf, 0.5)]
    assert len(whole) == 20 and np.allclose(np.diff(whole), 0.5)
    taken, last = [], -np.inf
    for chunk in np.array_split(t, 7):  # the sink sees a log chunk by chunk
        marks = _snapshot_marks(chunk, last, 0.5)
        taken.extend(chunk[marks])
        if len(marks):
            last = chunk[marks[-1]]
    assert np.array_equal(taken, whole)
    odd = np.array([0.0, 0.6, np.nan, 0.7, 0.2, 1.1, 1.2])  # NaN and a time going back take nothing
    assert _snapshot_marks(odd, -np.inf, 0.5).tolist() == [0, 1, 5]


def rrd_rows(path: Path) -> Counter:
    """Data rows per entity path, from Rerun's own `rerun rrd print` (static style rows left out)."""
    out = subprocess.run(
        [RERUN, "rrd", "print", str(path)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "RERUN_ANALYTICS": "false"},
    ).stdout
    rows: Counter = Counter()
    for m in re.finditer(r"with (\d+) rows .*? - (\S+) - data columns: \[(.*?)\]", out):
        n, entity, cols = int(m.group(1)), m.group(2), m.group(3)
        if any(c.startswith(("Scalars", "BarChart", "TextLog")) for c in cols.split()):
            rows[entity] += n
    return rows


def test_warm_up_compiles_every_models_kernel():
    """A first analysis says "compiling" while warm_up runs: nothing may compile after it (in a
    fresh interpreter, so that no other test has compiled them)."""
    script = (
        "from adsmon.service import warm_up\n"
        "from adsmon.core import crosscheck, kernel, wind\n"
        "warm_up()\n"
        "kernels = (kernel.run_steps, wind.run_wind_steps, crosscheck.run_crosscheck_steps)\n"
        "print([bool(k.signatures) for k in kernels])\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[True, True, True]", out.stdout + out.stderr


def test_rrd_verifies_with_rerun(tmp_path):
    rrd = tmp_path / "v.rrd"
    assert (
        CliRunner()
        .invoke(cli, ["analyze", str(LOGS / "b747_pitch_nofault.tlog"), "--save", str(rrd)])
        .exit_code
        == 0
    )
    done = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_bad_input_exits_2_with_one_line(tmp_path):
    for args in (["analyze", str(tmp_path / "missing.tlog")], ["inspect", str(tmp_path)]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 2
        assert result.output.count("\n") == 1 and result.output.startswith("adsmon: ")
    bad = tmp_path / "bad.toml"
    bad.write_text("[alpha]\nwindw = 3\n")
    result = CliRunner().invoke(cli, ["analyze", str(LOGS / "b747_table1-1.tlog"), "--config", str(bad)])
    assert result.exit_code == 2 and "alpha.windw" in result.output


def test_fail_on_fault_exit_codes():
    faulty = CliRunner().invoke(cli, ["analyze", str(LOGS / "b747_table1-1.tlog"), "--fail-on-fault"])
    clean = CliRunner().invoke(cli, ["analyze", str(LOGS / "b747_pitch_nofault.tlog"), "--fail-on-fault"])
    assert (faulty.exit_code, clean.exit_code) == (1, 0)


def test_fleet_analysis_in_parallel_one_bad_log_reported(shared_logs, tmp_path):
    reports = tmp_path / "reports"
    result = subprocess.run(
        [
            *ADSMON,
            "analyze",
            str(LOGS),
            str(shared_logs / "px4_quad_fmuv6c_flight.ulg"),
            "--report",
            str(reports),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2, result.stderr  # the others are analysed, but a log was not
    lines = result.stdout.splitlines()
    assert "b747_table1-2.tlog" in result.stdout and "beta1 beta2" in result.stdout
    assert any("px4_quad_fmuv6c_flight.ulg" in line and "no airspeed data" in line for line in lines)
    assert len(list(reports.glob("*.report.json"))) == 6


def test_inject_on_a_real_log(shared_logs):
    """Real noise: a real ALFA flight's pitot, triplex-emulated, with extra noise on probes 1 and 2."""
    log = shared_logs / "alfa_2018-07-30-16-39-00_3_nofailure.tlog"
    result = CliRunner().invoke(cli, ["analyze", str(log), "--inject", "table1-3", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["injected"]["faults"][0]["type"] == "noise"
    assert report["probes"]["tas"][0].startswith("VFR_HUD (emulated probe 1)")
    isolated = {(e["variable"], e["probe"]) for e in report["events"] if e["kind"] == "isolated"}
    assert {("tas", 1), ("tas", 2)} <= isolated


def test_inspect_says_what_is_missing(shared_logs):
    ok = CliRunner().invoke(cli, ["inspect", str(shared_logs / "ardupilot_plane_sitl_flight_simtruth.bin")])
    assert ok.exit_code == 0 and "monitorable: yes" in ok.output and "ARSP[0]" in ok.output
    assert "IMU[0]" in ok.output and "50.0 Hz" in ok.output
    # ArduPilot's AOA/SSA are estimates, not vanes: not monitored, so the pitot-only model.
    assert "model: wind" in ok.output and "AOA is not monitored" in ok.output
    alfa = CliRunner().invoke(cli, ["inspect", str(shared_logs / "alfa_2018-07-30-17-36-35.tlog")])
    assert "model: wind" in alfa.output and "ground velocity of GLOBAL_POSITION_INT" in alfa.output
    no = CliRunner().invoke(cli, ["inspect", str(shared_logs / "px4_quad_auavx21_sample.ulg")])
    assert no.exit_code == 0 and "monitorable: no (no airspeed data" in no.output


def start_run(port, tmp_path, *extra):
    """``adsmon run`` on a UDP port, once it listens (the compiled kernel loaded)."""
    from .test_live_session import QUIET_S, Adsmon

    report = tmp_path / "live.json"
    run = Adsmon(f"udpin:127.0.0.1:{port}", "--report", str(report), "--quiet-after", QUIET_S, *extra)
    assert run.wait_line("listening on"), run.lines
    return run, report


def test_live_run_matches_offline_and_survives_a_sender_restart(tmp_path):
    log = LOGS / "b747_table1-2.tlog"
    packets = tlog_packets(log)
    port = free_udp_port()
    run, report_path = start_run(port, tmp_path, "--save", str(tmp_path / "live.rrd"))
    try:
        half = len(packets) // 2
        send_udp(packets, port, speed=20.0, stop=half)
        assert run.wait_line("data_gap"), run.lines  # the sender is gone: a data_gap
        send_udp(packets, port, speed=20.0, start=half)  # and back
        assert run.wait_line("data_gap", count=2), run.lines
        run.stop()
    finally:
        run.kill()
    assert run.proc.returncode == 0, run.lines
    live = json.loads(report_path.read_text())
    offline = offline_report(log)

    def isolations(r):
        return [
            (e["variable"], e["probe"], e["t"])
            for e in r["events"]
            if e["kind"] in ("isolated", "readmitted")
        ]

    assert isolations(live) == isolations(offline)
    gaps = [e for e in live["events"] if e["kind"] == "data_gap"]
    assert gaps and gaps[0]["t"] < 131.0 < live["time"]["last"]  # reported mid-flight, then recovered
    assert live["counts"]["imu"] == 3000  # nothing lost
    assert live["counts"]["link_gaps"] == 2 == len([e for e in gaps if e.get("detail")])
    rows = rrd_rows(tmp_path / "live.rrd")
    assert 30 < rows["/beta/estimate"] < 3000 and rows["/events"] >= 3  # viewer-rate traces, every event


def test_live_pitot_only_real_flight_uses_the_wind_model_like_offline(tmp_path, shared_logs):
    """A real ALFA flight (pitot only, GPS) over UDP with two emulated pitots made noisy at 40 s."""
    log = shared_logs / "alfa_2018-07-30-17-36-35.tlog"
    port = free_udp_port()
    run, report_path = start_run(port, tmp_path, "--inject", "table1-3", "--fault-at", "40")
    try:
        send_udp(tlog_packets(log), port, speed=40.0)
        assert run.wait_line("data_gap"), run.lines
        run.stop()
    finally:
        run.kill()
    assert run.proc.returncode == 0, run.lines
    live = json.loads(report_path.read_text())
    offline = analyze_log(log, injection=Injection("table1-3", fault_at_s=40.0))
    assert live["model"] == offline["model"] and live["model"].startswith("wind")
    first = {}
    for r, name in ((live, "live"), (offline, "offline")):
        first[name] = {(e["variable"], e["probe"]) for e in r["events"] if e["kind"] == "isolated"}
    assert first["live"] == first["offline"] == {("tas", 1), ("tas", 2)}


def test_alert_sends_statustext_back_on_the_link(tmp_path):
    """adsmon run tcp:... --alert: a pymavlink ground station on the link gets the STATUSTEXT."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    gcs = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", source_system=1)
    texts: list[str] = []
    senders: set[tuple[int, int]] = set()
    stop = threading.Event()
    packets = tlog_packets(LOGS / "b747_table1-2.tlog")

    def ground_station():
        while gcs.port is None and not stop.is_set():
            gcs.recv()
            time.sleep(0.01)
        t0, sent = time.monotonic(), 0
        while not stop.is_set():
            due = sent < len(packets) and time.monotonic() - t0 >= (packets[sent][0] - packets[0][0]) / 10.0
            if due:
                gcs.write(packets[sent][1])
                sent += 1
            m = gcs.recv_match(type="STATUSTEXT", blocking=not due, timeout=0.001)
            if m is not None:
                texts.append(m.text)
                senders.add((m.get_srcSystem(), m.get_srcComponent()))

    proc = subprocess.Popen(
        [*ADSMON, "run", f"tcp:127.0.0.1:{port}", "--alert"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    gs = threading.Thread(target=ground_station, daemon=True)
    gs.start()
    wanted = ("adsmon: beta probe 1 isolated", "adsmon: beta probe 2 isolated")
    try:  # until both alerts have come back (or the run ended, or a generous bound)
        end = time.monotonic() + 120.0
        while time.monotonic() < end and proc.poll() is None and not all(w in texts for w in wanted):
            time.sleep(0.05)
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
        stop.set()
        gs.join(5)
    assert "adsmon: beta probe 1 isolated" in texts and "adsmon: beta probe 2 isolated" in texts
    assert len(senders) == 1 and all(sysid not in (0, 255) and comp != 0 for sysid, comp in senders)


def listening_addresses(port: int) -> set[str]:
    """Local addresses listening on a TCP port, from /proc/net/tcp (IPv4)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(":")
        if state == "0A" and int(hex_port, 16) == port:  # LISTEN
            found.add(".".join(str(int(address[i : i + 2], 16)) for i in (6, 4, 2, 0)))
    return found


def test_serve_web_binds_to_loopback_only(tmp_path):
    from .test_live_session import QUIET_S, Adsmon, web_viewer_ports

    port = free_udp_port()
    run = Adsmon(f"udpin:127.0.0.1:{port}", "--serve-web", "--quiet-after", QUIET_S)
    seen = set()
    try:
        assert run.wait_line("listening on"), run.lines
        send_udp(tlog_packets(LOGS / "b747_pitch_nofault.tlog")[:3000], port, speed=10.0)
        assert run.wait_line("web viewer:"), run.lines
        ports = web_viewer_ports(run.lines)
        for _ in range(200):
            seen = set().union(*(listening_addresses(p) for p in ports))
            if len(seen) and all(listening_addresses(p) for p in ports):
                break
            time.sleep(0.2)
        run.stop()
    finally:
        run.kill()
    assert seen == {"127.0.0.1"}


def test_bar_chart_columns_hold_what_logged_bar_charts_hold(tmp_path):
    """The MSE bars go to Rerun as one column (Rerun's Python API logs one bar chart at a time)."""
    import rerun as rr

    from adsmon.sinks.rerun import _bar_chart_column

    rows = np.array([[1.0, 2.0, 3.0], [0.5, 4.0, 0.25], [0.0, 7.5, 1.0]])
    logged, columns = tmp_path / "logged.rrd", tmp_path / "columns.rrd"
    one = rr.RecordingStream("logged")
    one.save(logged)
    for i, row in enumerate(rows):
        rr.set_time("t", duration=float(i), recording=one)
        rr.log("bars/tas", rr.BarChart(row), recording=one)
    one.flush()
    bulk = rr.RecordingStream("columns")
    bulk.save(columns)
    times = [rr.TimeColumn("t", duration=np.arange(3.0))]
    rr.send_columns("bars/tas", indexes=times, columns=[_bar_chart_column(rows)], recording=bulk)
    bulk.flush()

    def printed(path):
        out = subprocess.run([RERUN, "rrd", "print", "-vvv", str(path)], capture_output=True, text=True)
        return re.findall(r"(P\w*S|P0D) +┆ +(\[\{shape: \[3\].*?\}\}\])", out.stdout)

    assert len(printed(logged)) == 3
    assert printed(columns) == printed(logged)


def test_chunks_filtered_ahead_in_a_thread_equal_one_run():
    """The engine filters the next chunk in a worker thread while the sinks write this one: the
    chunks come in order, and the outputs are those of one run over the whole flight."""
    from adsmon.core.engine import FdiEngine
    from adsmon.core.types import ProbeLayout
    from adsmon.service import filtered_chunks
    from adsmon.synthetic import SensorNoise, flight_batch, pitch_manoeuvre

    layout = ProbeLayout((3, 3, 3))
    batch, _ = flight_batch(pitch_manoeuvre(), 30.0, layout=layout, noise=SensorNoise(air_every=2), seed=3)
    batch.probes[1500:, layout.column("alpha", 2)] += 0.05  # a fault, for events to compare
    whole = FdiEngine(layout).run(batch)
    threads = set()
    engine = FdiEngine(layout)
    run = engine.run
    engine.run = lambda chunk: threads.add(threading.current_thread().name) or run(chunk)
    pieces = list(filtered_chunks(engine, batch, 700))
    assert [len(c) for c, _ in pieces] == [700] * 4 + [len(batch) - 2800]
    assert any(name.startswith("adsmon-engine") for name in threads)
    np.testing.assert_array_equal(np.concatenate([c.t for c, _ in pieces]), batch.t)
    arrays = [f.name for f in dataclasses.fields(whole) if isinstance(getattr(whole, f.name), np.ndarray)]
    assert {"state", "fused", "mse", "threshold", "weight", "noise", "isolated", "bias"} <= set(arrays)
    for name in arrays:
        joined = np.concatenate([getattr(o, name) for _, o in pieces])
        np.testing.assert_array_equal(joined, getattr(whole, name), err_msg=name)

    def said(events):
        return [(e.t, e.kind, e.variable, e.probe, e.detail) for e in events]

    assert said(e for _, o in pieces for e in o.events) == said(whole.events)
    assert ("alpha", 2) in {(e.variable, e.probe) for e in whole.events if e.kind == "isolated"}


def test_a_sink_that_fails_stops_the_engine_thread_and_says_why():
    """A sink raising while the engine filters the next chunk: the error comes out, and no engine
    thread is left running."""
    from adsmon.core.engine import FdiEngine
    from adsmon.core.types import ProbeLayout
    from adsmon.service import filtered_chunks
    from adsmon.synthetic import flight_batch, pitch_manoeuvre

    layout = ProbeLayout((3, 3, 3))
    batch, _ = flight_batch(pitch_manoeuvre(), 20.0, layout=layout, seed=2)
    written = []
    with pytest.raises(OSError, match="disk full"):
        for chunk, _ in filtered_chunks(FdiEngine(layout), batch, 300):
            written.append(len(chunk))
            if len(written) == 2:
                raise OSError("disk full")
    assert written == [300, 300]
    assert not [t for t in threading.enumerate() if t.name.startswith("adsmon-engine")]


class CollectingSink:
    """A sink that keeps every chunk it is given (for comparing two analyses step by step)."""

    def __init__(self) -> None:
        self.chunks: list = []

    def start(self, info) -> None:
        self.info = info

    def write(self, batch, out) -> None:
        self.chunks.append((batch, out))

    def event(self, event) -> None:
        pass

    def close(self, counts) -> None:
        self.counts = counts


def caught_up(filter_ahead) -> None:
    """Wait until the worker has filtered every part it was given: on a busy machine it may lag the
    reader by any amount, and what it has done when the whole log is read is then less (the outputs
    are the same, what these tests count is not)."""
    if filter_ahead._last is not None:
        filter_ahead._last.result()


@pytest.fixture
def small_parts(monkeypatch):
    """The sample logs cut into the reader's parts and filtered ahead in chunks of 256 steps (the
    real sizes need logs of tens of minutes)."""
    import adsmon.service as service
    from adsmon.sinks import rerun as rerun_sink
    from adsmon.sources import mavlink

    from .conftest import _READ_LOG

    monkeypatch.setattr(service, "read_log", _READ_LOG)  # the real reader: it hands out the parts
    monkeypatch.setattr(mavlink, "PARTS_MIN_FRAMES", 1000)
    monkeypatch.setattr(service, "CHUNK_STEPS", 256)
    monkeypatch.setattr(service, "AHEAD_MAX_STEPS", 8 * 256)
    monkeypatch.setattr(service, "AHEAD_MARGIN_STEPS", 100)
    # The Rerun sink's sends cut the steps too (at 65,536 a sample log is one send).
    monkeypatch.setattr(rerun_sink, "BULK_SEND_STEPS", 1000)
    taken = []
    take = service.FilterAhead.take

    def recorded(self, *args):
        caught_up(self)
        taken.append(take(self, *args))
        return taken[-1]

    monkeypatch.setattr(service.FilterAhead, "take", recorded)
    return taken


def test_filtering_while_reading_gives_the_same_analysis(small_parts, tmp_path):
    """The engine filters the parts read so far while the rest is read: the report, the .rrd and
    every output of every step are those of the analysis that reads first and filters after."""
    from adsmon.core.types import joined
    from adsmon.sinks.rerun import RerunSink

    log = LOGS / "b747_perpignan_pitch.tlog"
    runs = {}
    for ahead in (True, False):
        sink = CollectingSink()
        name = "ahead" if ahead else "plain"
        analyze_log(
            log,
            sinks=[sink, RerunSink(save=tmp_path / f"{name}.rrd")],
            report_path=tmp_path / f"{name}.json",
            filter_while_reading=ahead,
        )
        runs[name] = sink
    assert len(small_parts) == 1 and small_parts[0] is not None  # taken
    assert (tmp_path / "ahead.json").read_bytes() == (tmp_path / "plain.json").read_bytes()
    assert rrd_rows(tmp_path / "ahead.rrd") == rrd_rows(tmp_path / "plain.rrd")
    ahead, plain = (runs[k].chunks for k in ("ahead", "plain"))
    assert len(ahead[0][0]) == 2048 and len(plain[0][0]) == 256  # what was filtered ahead: one chunk
    for name in ("batch", "outputs"):
        i = 0 if name == "batch" else 1
        a, b = joined([c[i] for c in ahead]), joined([c[i] for c in plain])
        for field in dataclasses.fields(a):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=field.name)
            elif isinstance(x, list):  # the events (NaN fields: compared as written)
                assert [e.as_dict() for e in x] == [e.as_dict() for e in y]
            else:
                assert x is y is None, field.name
    assert runs["ahead"].counts == runs["plain"].counts


def test_what_was_filtered_ahead_is_dropped_unless_the_whole_log_gives_the_same_steps(small_parts):
    """Filtered ahead from the parts, then judged against the whole log's assembly: a step that
    differs, or another configuration, and nothing of it is used (the log is filtered from the
    start); the same steps, and the engine's outputs are those of a plain run over them."""
    from adsmon.core.assemble import assemble
    from adsmon.core.config import EngineConfig
    from adsmon.core.models import engine_for
    from adsmon.core.types import joined
    from adsmon.service import FilterAhead
    from adsmon.sources.mavlink import read_tlog

    log = LOGS / "b747_perpignan_pitch.tlog"
    parts: list = []
    whole = assemble(read_tlog(log, on_part=parts.append))
    config = EngineConfig()

    def ahead():
        filter_ahead = FilterAhead(config, None)
        for part in parts:
            filter_ahead.offer(part)
        return filter_ahead

    probes = whole.batch.probes.copy()
    probes[300, 0] += 1e-9  # one reading, in the steps filtered ahead
    other = dataclasses.replace(whole, batch=dataclasses.replace(whole.batch, probes=probes))
    slower_settle = dataclasses.replace(config, settle_s=config.settle_s * 2)
    cases = [(other, config), (whole, slower_settle), (whole, config)]
    results = []
    for assembly, cfg in cases:
        filter_ahead = ahead()
        caught_up(filter_ahead)
        taken = filter_ahead.take(assembly, cfg)
        results.append(None if taken is None else (taken[0], list(taken[1])))
        filter_ahead.close()
    assert results[0] is None and results[1] is None
    engine, chunks = results[2]
    assert [len(c) for c, _ in chunks] == [2048] + [256] * 3 + [len(whole.batch) - 2048 - 768]
    out = joined([o for _, o in chunks])
    plain_engine = engine_for(whole.layout, whole.batch.velocity is not None, config)
    plain = plain_engine.run(whole.batch)
    for name in ("state", "mse", "threshold", "weight", "isolated", "bias", "noise"):
        np.testing.assert_array_equal(getattr(out, name), getattr(plain, name), err_msg=name)
    assert [e.as_dict() for e in out.events] == [e.as_dict() for e in plain.events]
    assert engine.counts == plain_engine.counts


def test_a_sink_that_fails_while_filtering_ahead_stops_the_worker(small_parts):
    """A sink raising while the worker filters the rest of the log (after what it filtered during
    the read): the sink's error comes out of the analysis, and the worker thread is gone."""

    class FullDisk(CollectingSink):
        def write(self, batch, out) -> None:
            super().write(batch, out)
            if len(self.chunks) == 2:
                raise OSError("disk full")

    sink = FullDisk()
    with pytest.raises(OSError, match="disk full"):
        analyze_log(LOGS / "b747_perpignan_pitch.tlog", sinks=[sink])
    assert small_parts[0] is not None and len(sink.chunks) == 2
    assert not [t for t in threading.enumerate() if t.name.startswith("adsmon-engine")]


def test_an_engine_error_while_filtering_ahead_drops_what_was_filtered(small_parts, monkeypatch):
    """The engine raising in the worker after its state moved on (a transient error): nothing it
    filtered is used, and the analysis is the plain one."""
    from adsmon.core.engine import FdiEngine

    log = LOGS / "b747_perpignan_pitch.tlog"
    plain = analyze_log(log, filter_while_reading=False)
    run = FdiEngine.run
    calls = []

    def once_failing(self, chunk):
        out = run(self, chunk)
        if threading.current_thread().name.startswith("adsmon-engine-ahead") and not calls:
            calls.append(len(chunk))
            raise MemoryError("transient")
        return out

    monkeypatch.setattr(FdiEngine, "run", once_failing)
    assert analyze_log(log) == plain
    assert calls and small_parts == [None]


def test_a_saved_rrd_follows_boot_sessions_with_and_without_a_landed_state(tmp_path):
    """Two boot sessions of one probe layout, a landed state only in the first: the .rrd holds both
    (the sink joins what it draws of chunks written across the sessions)."""
    from adsmon.sinks.rerun import RerunSink

    from .test_flight_phase import write_flight

    boots = ((100.0, 40.0), (2.0, 40.0))
    path = write_flight(tmp_path / "two_boots.tlog", boots=boots, landed=lambda t: "in_air", landed_boots={0})
    report = analyze_log(path, sinks=[RerunSink(save=tmp_path / "x.rrd")])
    assert [s["time"]["steps"] for s in report["sessions"]] == [2000, 2000]
    assert rrd_rows(tmp_path / "x.rrd")["/tas/estimate"] == 4000
