"""Every real log of ../shared/flightlogs is read; counts and ranges agree with pymavlink/pyulog."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import DFReader, mavutil
from pyulog import ULog
from scipy.spatial.transform import Rotation

from adsmon.core.assemble import NotMonitorableError, assemble
from adsmon.sources import detect_format, read_log

MONITORABLE = {
    "alfa_2018-07-30-16-29-45.tlog": "tlog",
    "alfa_2018-07-30-16-39-00_3_nofailure.tlog": "tlog",
    "alfa_2018-07-30-17-10-45.tlog": "tlog",
    "alfa_2018-07-30-17-36-35.tlog": "tlog",
    "alfa_2018-10-05-15-52-12_1_airspeed_reads_zero.tlog": "tlog",
    "ardupilot_quadplane_sitl_vtol.tlog": "tlog",
    "ardupilot_plane_ground_ph4mini_arsp.bin": "dataflash",
    "ardupilot_plane_sitl_flight_simtruth.bin": "dataflash",
    "px4_fw_ground_airspeed_corrupt_fixture.ulg": "ulog",
    "px4_vtol_cubeorange_ground_airspeed.ulg": "ulog",
}
NO_AIRSPEED = {
    "ardupilot_plane_bench_pixracer_truncated.bin": "dataflash",
    "px4_quad_auavx21_sample.ulg": "ulog",
    "px4_quad_fmuv6c_flight.ulg": "ulog",
}


def count_mavlink(path, types):
    """Independent loop: messages of each type from the vehicle (system 1 in these logs)."""
    log = mavutil.mavlink_connection(str(path))
    counts = dict.fromkeys(types, 0)
    while (m := log.recv_match(type=list(types))) is not None:
        if m.get_srcSystem() == 1:
            counts[m.get_type()] += 1
    return counts


def test_the_manifest_and_the_test_agree_on_the_files(shared_logs):
    on_disk = {p.name for p in shared_logs.iterdir() if p.suffix != ".md"}
    assert on_disk == set(MONITORABLE) | set(NO_AIRSPEED)


@pytest.mark.parametrize("name", sorted({**MONITORABLE, **NO_AIRSPEED}))
def test_format_detected_by_content(shared_logs, name, tmp_path):
    expected = {**MONITORABLE, **NO_AIRSPEED}[name]
    assert detect_format(shared_logs / name) == expected
    renamed = tmp_path / "no_extension"
    renamed.write_bytes((shared_logs / name).read_bytes()[:4096])
    assert detect_format(renamed) == expected


@pytest.mark.parametrize("name", sorted(NO_AIRSPEED))
def test_logs_without_airspeed_say_so_in_one_line(shared_logs, name):
    rec = read_log(shared_logs / name)
    assert rec.of_kind("imu") and rec.of_kind("attitude")
    with pytest.raises(NotMonitorableError, match="no airspeed data") as info:
        assemble(rec)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "name",
    [n for n in sorted(MONITORABLE) if n.startswith("alfa")] + ["ardupilot_quadplane_sitl_vtol.tlog"],
)
def test_tlogs_match_an_independent_pymavlink_loop(shared_logs, name):
    path = shared_logs / name
    ref = count_mavlink(path, ("RAW_IMU", "ATTITUDE", "VFR_HUD"))
    a = assemble(read_log(path))
    assert a.imu_label == "RAW_IMU[0]"
    dropped = a.counts.get("dropped_imu_repeated_time", 0) + a.counts.get("dropped_imu_late", 0)
    assert a.counts["imu"] == ref["RAW_IMU"] - dropped  # every IMU sample used or counted
    assert a.counts["attitude"] <= ref["ATTITUDE"]
    assert a.counts["air"] == ref["VFR_HUD"]
    used = a.batch.probes_fresh.sum() + sum(v for k, v in a.counts.items() if k.startswith("dropped_air"))
    assert used == a.counts["air"]  # every airspeed sample is used or counted as dropped
    assert a.probe_labels["tas"] == ["VFR_HUD"]
    assert a.airspeed_conversion == "e2t (AIRSPEED_AUTOCAL)"
    acc_z = a.batch.imu[:, 2]
    assert -11.5 < np.median(acc_z) < -8.0  # specific force, FRD: about -g
    assert np.all(np.diff(a.batch.t) > 0)
    assert np.all(np.isfinite(a.batch.gravity)) and np.all(np.abs(a.batch.gravity - 9.80) < 0.02)


def test_alfa_airspeed_is_true_airspeed_near_16_m_s(shared_logs):
    a = assemble(read_log(shared_logs / "alfa_2018-07-30-17-36-35.tlog"))
    tas = a.batch.probes[a.batch.probes_fresh[:, 0], 0]
    assert 14.0 < np.median(tas) < 22.0
    assert np.all(tas < 40)


def test_alfa_stuck_pitot_reads_exactly_zero(shared_logs):
    a = assemble(read_log(shared_logs / "alfa_2018-10-05-15-52-12_1_airspeed_reads_zero.tlog"))
    tas = a.batch.probes[a.batch.probes_fresh[:, 0], 0]
    assert np.all(tas == 0.0)


def test_sitl_dataflash_airspeed_matches_simulator_truth(shared_logs):
    """ARSP (EAS) x CTUN.E2T is the TAS the simulator flew (SIM2.As), within 3 %."""
    path = shared_logs / "ardupilot_plane_sitl_flight_simtruth.bin"
    a = assemble(read_log(path))
    assert a.airspeed_conversion == "e2t (CTUN)"
    # AOA/SSA are ArduPilot's AHRS estimates: not probes, out of the layout, and said so.
    assert a.probe_labels == {"tas": ["ARSP[0]"], "alpha": [], "beta": []}
    assert a.layout.counts == (1, 0, 0)
    assert "not a vane" in a.not_probes["AOA"]
    assert any(n.startswith("AOA is not monitored") for n in a.notes)
    reader = DFReader.DFReader_binary(str(path))
    sim_t, sim_as = [], []
    imu0 = 0
    while (m := reader.recv_match(type=["SIM2", "IMU"])) is not None:
        if m.get_type() == "SIM2":
            sim_t.append(m.TimeUS * 1e-6)
            sim_as.append(m.As)
        elif m.I == 0:
            imu0 += 1
    assert a.counts["imu"] == imu0
    fresh = a.batch.probes_fresh[:, 0]
    t, tas = a.batch.t[fresh], a.batch.probes[fresh, 0]
    truth = np.interp(t, sim_t, sim_as)
    flying = truth > 10
    assert flying.sum() > 100
    assert np.median(np.abs(tas[flying] / truth[flying] - 1)) < 0.03


def test_dataflash_units(shared_logs):
    """ATT degrees -> rad, IMU already SI: hand-checked against the first raw messages."""
    path = shared_logs / "ardupilot_plane_ground_ph4mini_arsp.bin"
    reader = DFReader.DFReader_binary(str(path))
    att = reader.recv_match(type="ATT")
    rec = read_log(path)
    ch = next(c for c in rec.channels if c.kind == "attitude")
    assert ch.t[0] == pytest.approx(att.TimeUS * 1e-6)
    assert ch.values[0, 0] == pytest.approx(np.radians(att.Roll))
    assert ch.values[0, 1] == pytest.approx(np.radians(att.Pitch))
    assert ch.values[0, 2] == pytest.approx(np.radians(att.Yaw))  # 0-360 deg, as ArduPilot logs it
    imu = next(c for c in rec.channels if c.label == "IMU[0]")
    assert {c.label for c in rec.channels if c.kind == "imu"} == {"IMU[0]", "IMU[1]"}  # IMU and IMU2
    assert -10.5 < np.median(imu.values[:, 2]) < -9.0
    assert rec.counts["airspeed_reported_unhealthy"] == 851  # ARSP Health = 0 all log


@pytest.mark.parametrize(
    "name", ["px4_vtol_cubeorange_ground_airspeed.ulg", "px4_fw_ground_airspeed_corrupt_fixture.ulg"]
)
def test_ulogs_match_pyulog(shared_logs, name):
    path = shared_logs / name
    ulog = ULog(
        str(path), message_name_filter_list=["sensor_combined", "airspeed"], disable_str_exceptions=True
    )
    sensor = next(d for d in ulog.data_list if d.name == "sensor_combined")
    airspeed = [d for d in ulog.data_list if d.name == "airspeed"]
    a = assemble(read_log(path))
    assert a.imu_label == "sensor_combined"
    assert a.counts["imu"] + a.counts.get("dropped_imu_repeated_time", 0) == len(sensor.data["timestamp"])
    assert a.counts["air"] == sum(len(d.data["timestamp"]) for d in airspeed)
    assert np.all(np.diff(a.batch.t) > 0)  # sorted, even where the file stores segments out of order
    # On the ground the specific force is minus gravity in the body frame the attitude gives
    # (the fixed-wing fixture lies on its side: roll 84 deg): a check of units, frame and quaternion.
    att = a.batch.attitude[a.batch.attitude_fresh]
    phi, theta = np.median(att[:, 0]), np.median(att[:, 1])
    expected = -9.81 * np.array([-np.sin(theta), np.sin(phi) * np.cos(theta), np.cos(phi) * np.cos(theta)])
    np.testing.assert_allclose(np.median(a.batch.imu[:, :3], axis=0), expected, atol=0.6)
    tas = a.batch.probes[a.batch.probes_fresh[:, 0], 0]
    assert np.all(np.abs(tas) < 15)  # ground: noise and wind only
    # The heading: the yaw of pyulog's quaternions by scipy's own Euler angles (z-y-x, NED).
    attitudes = ULog(str(path), message_name_filter_list=["vehicle_attitude"]).data_list
    q = next(d for d in attitudes if d.multi_id == 0).data
    quat = np.column_stack([q["q[1]"], q["q[2]"], q["q[3]"], q["q[0]"]]).astype(np.float64)  # x y z w
    yaw = Rotation.from_quat(quat).as_euler("ZYX")[:, 0]
    channel = next(c for c in read_log(path).channels if c.kind == "attitude")
    np.testing.assert_allclose(channel.values[:, 2], yaw, atol=1e-5)
    heading = a.batch.heading[a.batch.attitude_fresh]
    assert len(heading) > 100 and np.isin(heading, channel.values[:, 2]).all()


def test_corrupt_ulog_is_sorted_and_says_so(shared_logs):
    rec = read_log(shared_logs / "px4_fw_ground_airspeed_corrupt_fixture.ulg")
    a = assemble(rec)
    assert a.counts["reordered_imu"] > 0
    assert rec.notes  # pyulog's corruption report is passed on


def test_tlog_heading_is_the_attitudes_yaw(shared_logs):
    """The heading the pitot-only model starts its wind from: ATTITUDE.yaw (rad), as pymavlink reads it."""
    path = shared_logs / "alfa_2018-07-30-17-36-35.tlog"
    conn = mavutil.mavlink_connection(str(path))
    yaws = []
    while (m := conn.recv_match(type="ATTITUDE")) is not None:
        yaws.append(m.yaw)
    a = assemble(read_log(path))
    heading = a.batch.heading[a.batch.attitude_fresh]
    assert len(heading) > 0.9 * len(yaws) and np.all(np.abs(heading) <= np.pi)
    assert np.isin(heading, np.array(yaws)).all()
