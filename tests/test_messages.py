"""What a user is told: how much of a log was read and what was dropped, logs with too little to
monitor, instance names, and event times since the log's start."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from adsmon.cli import main as adsmon
from adsmon.cli import summary_lines
from adsmon.core.assemble import NotMonitorableError
from adsmon.service import analyze_log, inspect_log
from fault_injector.tlog import TlogWriter

from .conftest import ROOT

SAMPLE = ROOT / "logs" / "b747_perpignan_pitch.tlog"


def imu_tlog(path, n, interval_s):
    with TlogWriter(path) as w:
        for i in range(n):
            t_us = int(i * interval_s * 1e6)
            w.send(i * interval_s, w.mav.raw_imu_encode(t_us, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
            w.send(i * interval_s, w.mav.attitude_encode(t_us // 1000, 0.0, 0.0, 0, 0, 0, 0))
            w.send(i * interval_s, w.mav.vfr_hud_encode(20.0, 18.0, 0, 0, 0, 0))  # a pitot: not groundspeed
    return path


@pytest.mark.parametrize(
    ("n", "interval_s", "words"),
    [(7, 1.0, "IMU at 1.00 Hz: at least 2 Hz needed"), (30, 0.02, "no probe has a full MSE window")],
)
def test_too_little_to_monitor_is_not_monitorable(tmp_path, n, interval_s, words):
    path = imu_tlog(tmp_path / "little.tlog", n, interval_s)
    info = inspect_log(path)
    assert info["monitorable"] is False and words in info["missing"]
    with pytest.raises(NotMonitorableError, match=words):
        analyze_log(path)
    shown = CliRunner().invoke(adsmon, ["inspect", str(path)])
    assert "monitorable: no (" in shown.output and words in shown.output


def test_enough_to_monitor_still_is(tmp_path):
    path = imu_tlog(tmp_path / "enough.tlog", 200, 0.02)  # 4 s at 50 Hz: a 50-sample window fits
    assert inspect_log(path)["monitorable"] is True


def test_raw_imu_without_an_id_field_is_instance_0_not_its_message_id(shared_logs):
    info = inspect_log(shared_logs / "ardupilot_quadplane_sitl_vtol.tlog")
    labels = [c["label"] for c in info["channels"] if c["kind"] == "imu"]
    assert "RAW_IMU[0]" in labels and "RAW_IMU[27]" not in labels
    assert info["imu"] == "RAW_IMU[0]"


def test_the_summary_says_what_the_autopilot_flagged_unhealthy(shared_logs):
    report = analyze_log(shared_logs / "ardupilot_plane_ground_ph4mini_arsp.bin")
    unhealthy = report["counts"]["source_airspeed_reported_unhealthy"]
    assert unhealthy > 0
    data = [line for line in summary_lines(report) if line.startswith("  data:")]
    assert len(data) == 1 and f"{unhealthy} airspeed samples the autopilot flagged unhealthy" in data[0]


def test_the_summary_of_a_damaged_log_says_how_much_was_read_and_dropped(shared_logs, tmp_path):
    source = (shared_logs / "ardupilot_plane_sitl_flight_simtruth.bin").read_bytes()
    cut = tmp_path / "half.bin"
    cut.write_bytes(source[: len(source) // 2])  # the second half of the flight is lost
    data = bytearray(source)
    rng = np.random.default_rng(1)
    for _ in range(200):
        data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
    flipped = tmp_path / "flipped.bin"
    flipped.write_bytes(bytes(data))

    line = next(x for x in summary_lines(analyze_log(flipped)) if x.startswith("  data:"))
    assert "corrupt stretches of the file skipped" in line
    whole = analyze_log(shared_logs / "ardupilot_plane_sitl_flight_simtruth.bin")["coverage"]
    half = analyze_log(cut)["coverage"]
    assert half["imu_covered_s"] < 0.6 * whole["imu_covered_s"]
    assert abs(whole["imu_covered_s"] - whole["log_span_s"]) < 1.0


def test_event_times_are_also_given_since_the_log_start(tmp_path):
    result = CliRunner().invoke(adsmon, ["analyze", str(SAMPLE), "--report", str(tmp_path / "r.json")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "r.json").read_text())
    first = report["time"]["first"]
    isolated = [e for e in report["events"] if e["kind"] == "isolated"]
    assert isolated and all(abs(e["t_since_start_s"] - (e["t"] - first)) < 1e-6 for e in isolated)
    iso = report["isolations"][0]
    assert abs(iso["from_since_start_s"] - (iso["from"] - first)) < 1e-6
    assert f"[{iso['from'] - first:.2f} s in]" in result.output
