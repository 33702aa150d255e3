"""Flight phase and what is a sensor, as the sources give them: parameters (minimum airspeed), the
landed state held into the steps (offline and live alike), estimates that are not probes, and a
vehicle reboot inside one log (boot sessions analysed apart). Real logs of ../shared/flightlogs and
real MAVLink bytes written with pymavlink."""

from __future__ import annotations

import contextlib
import io
import math

import numpy as np
import pytest
from pymavlink import DFReader, mavutil
from pyulog import ULog

from adsmon.cli import summary_lines
from adsmon.core.assemble import NotMonitorableError, assemble, assemble_sessions
from adsmon.core.stream import StreamingAssembler
from adsmon.service import analyze_log, inspect_log
from adsmon.sources.adapter import ULOG_TOPICS, MavlinkAdapter, ulog_channels
from adsmon.sources.mavlink import READ_TYPES
from fault_injector.tlog import TlogWriter

from .conftest import ROOT
from .conftest import read_log_cached as read_log

SITL_BIN = "ardupilot_plane_sitl_flight_simtruth.bin"
MAV_LANDED_STATE = {"on_ground": 1, "in_air": 2, "takeoff": 3}
G0 = 9.80665


def write_flight(
    path,
    boots=((100.0, 30.0),),
    mav_type=1,
    autopilot=3,
    params=(),
    params_in_every_boot=True,
    landed=None,
    landed_boots=None,
    airspeed=20.0,
    groundspeed=18.0,
    aoa_ssa=False,
    gap=None,
):
    """A steady level flight as real MAVLink bytes: per boot ``(start boot time s, seconds)``,
    RAW_IMU and ATTITUDE at 50 Hz, VFR_HUD at 10 Hz, a heartbeat a second, the parameters once at
    the start of each boot (or of the first only), EXTENDED_SYS_STATE at 2 Hz from
    ``landed(t since boot start)`` (a state name; in the boots of ``landed_boots`` only, if given),
    AOA_SSA if asked; ``gap = (from, to)`` in boot
    time leaves the IMU out (a data gap)."""
    stamp = 1.767e9
    rng = np.random.default_rng(3)
    with TlogWriter(path) as w:
        m = w.mav
        for boot, (t0, seconds) in enumerate(boots):
            w.send(stamp, m.heartbeat_encode(mav_type, autopilot, 0, 0, 4))
            for i, (name, value) in enumerate(params if boot == 0 or params_in_every_boot else ()):
                w.send(stamp, m.param_value_encode(name.encode(), value, 9, len(params), i))
            for k in range(int(seconds * 50)):
                t = t0 + k * 0.02
                stamp += 0.02
                if gap is not None and gap[0] <= t < gap[1]:
                    continue
                if k % 50 == 0:
                    w.send(stamp, m.heartbeat_encode(mav_type, autopilot, 0, 0, 4))
                noise = rng.normal(size=6)
                acc = [int(round(v)) for v in (noise[0], noise[1], -1000 + noise[2])]  # mG
                w.send(stamp, m.raw_imu_encode(int(round(t * 1e6)), *acc, 0, 0, 0, 0, 0, 0, 0, 0))
                w.send(stamp, m.attitude_encode(int(round(t * 1000)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                if k % 5 == 0:
                    eas = airspeed + 0.1 * noise[3]
                    gs = eas if groundspeed is None else groundspeed
                    w.send(stamp, m.vfr_hud_encode(eas, gs, 90, 50, 100.0, 0.0))
                    if aoa_ssa:
                        w.send(stamp, m.aoa_ssa_encode(int(round(t * 1e6)), 2.0, 0.0))
                if landed is not None and k % 25 == 0 and (landed_boots is None or boot in landed_boots):
                    state = MAV_LANDED_STATE[landed(t - t0)]
                    w.send(stamp, m.extended_sys_state_encode(0, state))
    return path


def streamed(path, plan):
    """Steps of the live assembler fed message by message (as ``adsmon run`` does)."""
    stream = StreamingAssembler(plan)
    adapter = MavlinkAdapter(stream, {})
    batches = []
    log = mavutil.mavlogfile(str(path), robust_parsing=True)
    with contextlib.redirect_stdout(io.StringIO()):
        while (msg := log.recv_match(type=set(READ_TYPES))) is not None:
            adapter.feed(msg)
            if stream.has_steps:
                batches.append(stream.take())
    log.close()
    stream.flush()
    if stream.has_steps:
        batches.append(stream.take())
    return batches, stream


# -- parameters: the minimum airspeed ------------------------------------------------------------


@pytest.mark.parametrize(
    "name, value, label",
    [
        (SITL_BIN, 9.0, "ARSPD_FBW_MIN"),
        ("ardupilot_quadplane_sitl_vtol.tlog", 10.0, "ARSPD_FBW_MIN"),
        ("px4_vtol_cubeorange_ground_airspeed.ulg", 19.0, "FW_AIRSPD_MIN"),
        ("px4_fw_ground_airspeed_corrupt_fixture.ulg", 6.0, "FW_AIRSPD_MIN"),
    ],
)
def test_minimum_airspeed_from_the_logs_own_parameters(shared_logs, name, value, label):
    rec = read_log(shared_logs / name)
    a = assemble(rec)
    assert (a.min_airspeed_m_s, a.min_airspeed_label) == (value, label)
    assert a.plan.min_airspeed_m_s == value
    assert rec.parameters[label] == value
    assert len(rec.parameters) > 900  # the whole parameter set, not only the few adsmon uses
    assert label not in a.unused_channels  # settings are not data channels


def test_dataflash_parameters_match_pymavlink(shared_logs):
    reader = DFReader.DFReader_binary(str(shared_logs / SITL_BIN))
    want = {}
    while (m := reader.recv_match(type="PARM")) is not None:
        want[m.Name] = m.Value
    got = read_log(shared_logs / SITL_BIN).parameters
    assert got == pytest.approx(want)
    assert (got["ARSPD_TYPE"], got["ARSPD_USE"]) == (2.0, 0.0)


def test_newer_airspeed_min_wins_and_no_parameter_means_none(tmp_path):
    both = write_flight(tmp_path / "both.tlog", params=[("ARSPD_FBW_MIN", 9.0), ("AIRSPEED_MIN", 12.5)])
    a = assemble(read_log(both))
    assert (a.min_airspeed_m_s, a.min_airspeed_label) == (12.5, "AIRSPEED_MIN")
    bare = assemble(read_log(write_flight(tmp_path / "bare.tlog")))
    assert bare.min_airspeed_m_s is None and bare.min_airspeed_label is None


# -- the landed state, held into the steps ---------------------------------------------------------


def test_sitl_dataflash_is_on_the_ground_where_stat_says_so(shared_logs):
    """STAT.isFlying (ArduPlane) held at each IMU step; the issue's ground isolations (7.8-14.5 s)
    all fall in the landed stretch."""
    path = shared_logs / SITL_BIN
    a = assemble(read_log(path))
    assert a.landed_label == "STAT"
    reader = DFReader.DFReader_binary(str(path))
    stat_t, flying = [], []
    while (m := reader.recv_match(type="STAT")) is not None:
        stat_t.append(m.TimeUS * 1e-6)
        flying.append(m.isFlying)
    stat_t, flying = np.array(stat_t), np.array(flying)
    t = a.batch.t
    idx = np.searchsorted(stat_t, t + 1e-6, side="right") - 1
    want = np.where(idx >= 0, flying[np.clip(idx, 0, None)] == 0, False)
    np.testing.assert_array_equal(a.batch.landed, want)
    ground = (t > 7.8) & (t < 14.5)
    assert ground.sum() > 300 and a.batch.landed[ground].all()
    assert not a.batch.landed[(t > 20) & (t < 50)].any()  # flying in between
    assert a.batch.landed[t > 56].all()  # and on the ground again at the end


def test_px4_land_detector_held_into_the_steps(shared_logs):
    path = shared_logs / "px4_vtol_cubeorange_ground_airspeed.ulg"
    a = assemble(read_log(path))
    assert a.landed_label == "vehicle_land_detected"
    ulog = ULog(str(path), message_name_filter_list=["vehicle_land_detected"])
    d = ulog.data_list[0].data
    t_src, landed = d["timestamp"] * 1e-6, d["landed"].astype(bool)
    idx = np.searchsorted(t_src, a.batch.t + 1e-6, side="right") - 1
    want = np.where(idx >= 0, landed[np.clip(idx, 0, None)], False)
    np.testing.assert_array_equal(a.batch.landed, want)
    assert want.any() and not want.all()  # the detector's short "airborne" spell at 22.7-23.8 s


def test_no_landed_state_is_none(shared_logs):
    for name in ("px4_fw_ground_airspeed_corrupt_fixture.ulg", "alfa_2018-07-30-17-36-35.tlog"):
        a = assemble(read_log(shared_logs / name))
        assert a.batch.landed is None and a.landed_label is None


def test_extended_sys_state_offline_and_live_give_the_same_steps(tmp_path):
    """ON_GROUND for 8 s, TAKEOFF for 4 s, then IN_AIR: landed only where the source says on the
    ground, and the streaming assembler holds exactly the offline states."""

    def phase(s):
        return "on_ground" if s < 8.0 else "takeoff" if s < 12.0 else "in_air"

    path = write_flight(tmp_path / "phases.tlog", landed=phase, params=[("ARSPD_TYPE", 1.0)])
    offline = assemble(read_log(path))
    assert offline.landed_label == "EXTENDED_SYS_STATE"
    t, landed = offline.batch.t, offline.batch.landed
    since = t - 100.0
    assert landed[(since > 0.5) & (since < 7.9)].all()
    assert not landed[since > 8.6].any()
    batches, _ = streamed(path, offline.plan)
    live_t = np.concatenate([b.t for b in batches])
    live_landed = np.concatenate([b.landed for b in batches])
    np.testing.assert_array_equal(live_t, t)
    np.testing.assert_array_equal(live_landed, landed)


# -- what is a sensor ------------------------------------------------------------------------------


def test_sitl_aoa_is_not_a_probe_and_does_not_select_the_five_state_model(shared_logs):
    info = inspect_log(shared_logs / SITL_BIN)
    assert info["probes"] == {"tas": ["ARSP[0]"], "alpha": [], "beta": []}  # ARSPD_USE=0: still a pitot
    assert "not a vane" in info["not_probes"]["AOA"]
    assert not info["model"].startswith("five-state")
    assert info["min_airspeed"] == {"m_s": 9.0, "parameter": "ARSPD_FBW_MIN"}
    assert info["landed_state"] == "STAT"
    assert not any(c["kind"] == "parameter" for c in info["channels"])
    assert info["parameters"] > 1000


def test_ardupilot_aoa_ssa_over_mavlink_is_not_a_probe(tmp_path):
    a = assemble(read_log(write_flight(tmp_path / "aoa.tlog", aoa_ssa=True, params=[("ARSPD_TYPE", 1.0)])))
    assert a.layout.counts == (1, 0, 0) and a.probe_labels["tas"] == ["VFR_HUD"]
    assert "AOA_SSA" in a.not_probes and "not a vane" in a.not_probes["AOA_SSA"]
    assert any(n.startswith("AOA_SSA is not monitored") for n in a.notes)
    # The same message from an autopilot that is not ArduPilot (PX4 here) is a vane.
    px4 = assemble(read_log(write_flight(tmp_path / "px4.tlog", autopilot=12, aoa_ssa=True)))
    assert px4.layout.counts == (1, 1, 1) and not px4.not_probes


def test_a_companion_computers_heartbeat_does_not_change_what_the_vehicle_is(tmp_path):
    path = tmp_path / "companion.tlog"
    with TlogWriter(path) as w:
        m = w.mav
        companion = TlogWriter.__new__(TlogWriter)  # same system, another component
        companion._file, companion.mav = w._file, type(m)(None, srcSystem=1, srcComponent=191)
        w.send(1.0, m.heartbeat_encode(1, 3, 0, 0, 4))  # the ArduPilot flight controller
        for k in range(200):
            t = 10.0 + k * 0.02
            if k % 50 == 25:
                companion.send(t, companion.mav.heartbeat_encode(18, 8, 0, 0, 4))  # onboard controller
            w.send(t, m.raw_imu_encode(int(t * 1e6), 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
            w.send(t, m.attitude_encode(int(t * 1000), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            w.send(t, m.vfr_hud_encode(20.0, 19.0, 90, 50, 100.0, 0.0))
            w.send(t, m.aoa_ssa_encode(int(t * 1e6), 2.0, 0.0))
    a = assemble(read_log(path))
    assert "AOA_SSA" in a.not_probes and a.layout.counts == (1, 0, 0)


def test_a_copter_whose_vfr_hud_airspeed_is_its_groundspeed_is_not_monitored(tmp_path):
    path = write_flight(tmp_path / "copter.tlog", mav_type=2, groundspeed=None)
    rec = read_log(path)
    with pytest.raises(NotMonitorableError, match="no airspeed sensor .*multicopter") as info:
        assemble(rec)
    assert "\n" not in str(info.value)
    out = inspect_log(path)
    assert out["monitorable"] is False and "MAV_TYPE 2" in out["missing"]


def test_airspeed_equal_to_groundspeed_is_an_estimate_even_on_a_plane(tmp_path):
    path = write_flight(tmp_path / "same.tlog", groundspeed=None, autopilot=12)
    with pytest.raises(NotMonitorableError, match="equals its groundspeed"):
        assemble(read_log(path))


def test_no_airspeed_sensor_configured_is_an_estimate(tmp_path):
    none = write_flight(tmp_path / "type0.tlog", params=[("ARSPD_TYPE", 0.0)])
    with pytest.raises(NotMonitorableError, match="ARSPD_TYPE = 0"):
        assemble(read_log(none))
    # ARSPD_USE = 0 only keeps the autopilot from flying on the sensor: it is still a pitot.
    unused = write_flight(tmp_path / "use0.tlog", params=[("ARSPD_TYPE", 2.0), ("ARSPD_USE", 0.0)])
    a = assemble(read_log(unused))
    assert a.probe_labels["tas"] == ["VFR_HUD"] and not a.not_probes


def test_project_triplex_samples_keep_every_probe():
    a = assemble(read_log(ROOT / "logs" / "b747_table1-1.tlog"))
    assert a.layout.counts == (3, 3, 3)
    assert a.probe_labels["alpha"] == [f"NAMED_VALUE_FLOAT AOA{i}" for i in (1, 2, 3)]
    assert not a.not_probes
    assert a.batch.landed is None and a.min_airspeed_m_s is None


def test_px4_airspeed_validated_without_a_sensor_topic_is_an_estimate(shared_logs):
    path = shared_logs / "px4_fw_ground_airspeed_corrupt_fixture.ulg"
    ulog = ULog(str(path), message_name_filter_list=list(ULOG_TOPICS), disable_str_exceptions=True)
    topics = [(d.name, d.multi_id, d.data) for d in ulog.data_list]
    with_sensor = {c.label: c.estimate for c in ulog_channels(topics, ulog.initial_parameters)}
    assert with_sensor["airspeed_validated"] == "" and with_sensor["airspeed[0]"] == ""
    no_topic = [t for t in topics if t[0] != "airspeed"]
    channels = ulog_channels(no_topic, ulog.initial_parameters)
    validated = next(c for c in channels if c.label == "airspeed_validated")
    assert "no airspeed sensor topic" in validated.estimate
    params = {**ulog.initial_parameters, "SYS_HAS_NUM_ASPD": 0}
    marked = next(c for c in ulog_channels(topics, params) if c.label == "airspeed_validated")
    assert marked.estimate.startswith("SYS_HAS_NUM_ASPD = 0")


# -- a reboot inside one log -----------------------------------------------------------------------


def test_a_reboot_starts_a_new_session_analysed_apart(tmp_path):
    """Boot 1 at 100-130 s, then the vehicle reboots and its clock starts again at 2 s (with a
    1 s IMU gap at 12-13 s): two sessions, each on its own clock, none of boot 2 dropped as late."""
    path = write_flight(tmp_path / "two_boots.tlog", boots=((100.0, 30.0), (2.0, 25.0)), gap=(12.0, 13.0))
    rec = read_log(path)
    assert rec.session_count == 2 and rec.counts["reboots"] == 1
    first, second = rec.sessions()
    assert first.parameters == second.parameters == {}
    found = assemble_sessions(rec)
    assert [a.session for a in found] == [0, 1]
    assert 99.9 < found[0].batch.t[0] and found[0].batch.t[-1] < 130.0
    assert 1.9 < found[1].batch.t[0] < 2.1 and found[1].batch.t[-1] < 27.0
    assert len(found[0].batch) == 1500 and len(found[1].batch) == 1250 - 50  # every IMU sample kept
    assert not any("late" in k for a in found for k in a.counts)
    single = assemble(rec)  # the first session, said so
    assert len(single.batch) == 1500 and any("2 boot sessions" in n for n in single.notes)

    report = analyze_log(path)
    assert [s["session"] for s in report["sessions"]] == [1, 2]
    assert [s["time"]["steps"] for s in report["sessions"]] == [1500, 1200]
    assert report["counts"]["imu"] == 2700
    assert sum(s["counts"]["imu"] for s in report["sessions"]) == 2700
    assert report["events"] and all(e["session"] in (1, 2) for e in report["events"])
    gaps = [e for e in report["events"] if e["kind"] == "data_gap"]
    assert [(e["session"], math.floor(e["t"])) for e in gaps] == [(2, 13)]
    assert any("2 boot sessions" in n for n in report["notes"])
    assert report["time"]["seconds"] == pytest.approx(29.98 + 24.98)
    summary = summary_lines(report)
    assert summary[0].split(": ")[1].startswith("55.0 s, 2700 IMU steps")  # not last - first of two clocks


def test_a_later_boot_keeps_the_parameters_sent_once(tmp_path):
    """A ground station downloads the parameters at its first connection only."""
    params = [("ARSPD_TYPE", 0.0), ("AIRSPEED_MIN", 14.0)]
    path = write_flight(
        tmp_path / "params_once.tlog",
        boots=((100.0, 5.0), (2.0, 5.0)),
        params=params,
        params_in_every_boot=False,
    )
    rec = read_log(path)
    assert [r.parameters for r in rec.sessions()] == [dict(params)] * 2
    for found in assemble_sessions(rec):  # each session knows there is no pitot and the minimum
        assert isinstance(found, NotMonitorableError) and "ARSPD_TYPE = 0" in str(found)
    rec_ok = read_log(
        write_flight(
            tmp_path / "min_once.tlog",
            boots=((100.0, 5.0), (2.0, 5.0)),
            params=[("AIRSPEED_MIN", 14.0)],
            params_in_every_boot=False,
        )
    )
    assert [a.min_airspeed_m_s for a in assemble_sessions(rec_ok)] == [14.0, 14.0]


def test_a_single_boot_report_has_no_sessions(tmp_path):
    report = analyze_log(write_flight(tmp_path / "one.tlog", gap=(112.0, 113.0)))
    assert "sessions" not in report and "seconds" not in report["time"]
    assert report["events"] and all("session" not in e for e in report["events"])
    assert report["time"]["steps"] == 1450


def test_a_replayed_burst_is_not_a_reboot(tmp_path):
    """A stretch that jumps back 15 s from 300 s (a ground station replaying its buffer) is late
    data of the same boot, counted and dropped, not a new session."""
    path = write_flight(tmp_path / "burst.tlog", boots=((280.0, 20.0), (285.0, 2.0), (300.0, 5.0)))
    rec = read_log(path)
    assert rec.session_count == 1 and "reboots" not in rec.counts
    a = assemble(rec)
    assert a.counts["dropped_imu_late"] == 100


def test_the_live_assembler_restarts_its_clock_after_a_reboot(tmp_path):
    path = write_flight(tmp_path / "two_boots_live.tlog", boots=((100.0, 10.0), (2.0, 10.0)))
    plan = assemble(read_log(path)).plan
    batches, stream = streamed(path, plan)
    t = np.concatenate([b.t for b in batches])
    assert stream.sessions == 2 and stream.counts["reboots"] == 1
    assert len(t) == 1000 and "dropped_imu_late" not in stream.counts  # the second boot is kept
    assert np.sum(np.diff(t) < 0) == 1  # one jump back, which the engine sees as a gap
