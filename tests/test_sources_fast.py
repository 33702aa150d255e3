"""The fast tlog and dataflash readers give pymavlink's Recording: same samples, same counts.

Every .tlog and .bin of ../shared/flightlogs and logs/ (dataflash logs whole; tlogs as a slice
of their first bytes, which pymavlink reads in well under a second), and fuzzed copies (cut and
bit-flipped as in test_sources_bad_input), are read both ways and compared array by array.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from adsmon.sources import SourceError, fast_dataflash, fast_mavlink
from adsmon.sources.adapter import MAVLINK_TYPES
from adsmon.sources.dataflash import read_dataflash
from adsmon.sources.mavlink import read_tlog

from .conftest import ROOT, SHARED_LOGS

TLOGS = sorted(p.name for p in SHARED_LOGS.glob("*.tlog"))
BINS = sorted(p.name for p in SHARED_LOGS.glob("*.bin"))
SAMPLES = sorted(p.name for p in (ROOT / "logs").glob("*.tlog"))
#: A tlog slice: a few thousand frames, every message type of the log's first seconds.
TLOG_SLICE = 120_000


def assert_same(fast, slow):
    """Two Recordings are equal: counts, notes, and every channel's arrays, bit for bit."""
    assert fast.counts == slow.counts
    assert fast.notes == slow.notes
    assert [(c.kind, c.label) for c in fast.channels] == [(c.kind, c.label) for c in slow.channels]
    for a, b in zip(fast.channels, slow.channels, strict=True):
        assert (a.priority, a.estimate, a.session) == (b.priority, b.estimate, b.session), a.label
        assert a.t.shape == b.t.shape and a.values.shape == b.values.shape, a.label
        assert np.array_equal(a.t, b.t, equal_nan=True), a.label
        assert np.array_equal(a.values, b.values, equal_nan=True), a.label


def both_ways(reader, path):
    """``(fast, pymavlink)`` results of one reader: Recordings, or the one-line errors."""
    out = []
    for fast in (True, False):
        try:
            out.append(reader(path, fast=fast))
        except SourceError as exc:
            out.append(str(exc))
    return out


def compare(reader, path):
    fast, slow = both_ways(reader, path)
    if isinstance(slow, str) or isinstance(fast, str):
        assert fast == slow
        return None
    assert_same(fast, slow)
    return fast


def write_slice(source, tmp_path, name, size):
    path = tmp_path / name
    path.write_bytes(source.read_bytes()[:size])
    return path


@pytest.mark.parametrize("name", TLOGS)
def test_real_tlogs_read_fast_as_pymavlink(shared_logs, tmp_path, name):
    path = write_slice(shared_logs / name, tmp_path, name, TLOG_SLICE)
    data = np.fromfile(path, np.uint8)
    assert fast_mavlink.fast_path_refusal(data, MAVLINK_TYPES) == ""
    rec = compare(read_tlog, path)
    assert rec.counts["messages"] > 100


@pytest.mark.parametrize("name", SAMPLES)
def test_sample_tlogs_read_fast_as_pymavlink(tmp_path, name):
    path = write_slice(ROOT / "logs" / name, tmp_path, name, TLOG_SLICE // 2)
    assert compare(read_tlog, path).of_kind("tas")  # the triplex NAMED_VALUE_FLOAT


@pytest.mark.parametrize("name", BINS)
def test_real_dataflash_logs_read_fast_as_dfreader(shared_logs, name):
    path = shared_logs / name
    assert fast_dataflash.read_fast(path, np.fromfile(path, np.uint8)) is not None  # not declined
    rec = compare(read_dataflash, path)
    assert rec.of_kind("imu") and rec.counts["messages"] > 500


def _mutants(source: bytes, rng: np.random.Generator, n: int, longest: int):
    for _ in range(n):
        data = bytearray(source[: int(rng.integers(longest // 4, longest))])
        for _ in range(int(rng.integers(0, 40))):
            data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
        yield bytes(data)


@pytest.mark.parametrize(
    ("name", "count"),
    [("alfa_2018-07-30-16-39-00_3_nofailure.tlog", 12), ("ardupilot_quadplane_sitl_vtol.tlog", 12)],
)
def test_fuzzed_tlogs_read_fast_as_pymavlink_and_bad_frames_counted(shared_logs, tmp_path, name, count):
    """Cut, bit-flipped copies (MAVLink 2 and MAVLink 1 logs): the same frames lost, the same count."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    bad = []
    for i, data in enumerate(_mutants((shared_logs / name).read_bytes(), rng, count, TLOG_SLICE)):
        path = tmp_path / f"mutant{i}.tlog"
        path.write_bytes(data)
        rec = compare(read_tlog, path)
        if rec is not None:
            bad.append(rec.counts.get("bad_data", 0))
    assert len(bad) >= count // 2 and sum(b > 0 for b in bad) >= count // 4, bad


def test_fuzzed_dataflash_reads_fast_as_dfreader_and_corrupt_stretches_counted(shared_logs, tmp_path):
    """Cut, bit-flipped copies of the SITL log: DFReader's samples, its corrupt stretches counted."""
    name = "ardupilot_plane_sitl_flight_simtruth.bin"
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    fast_ones, corrupt = 0, []
    for i, data in enumerate(_mutants((shared_logs / name).read_bytes(), rng, 16, 400_000)):
        path = tmp_path / f"mutant{i}.bin"
        path.write_bytes(data)
        fast_ones += fast_dataflash.read_fast(path, np.frombuffer(data, np.uint8)) is not None
        rec = compare(read_dataflash, path)
        if rec is not None:
            corrupt.append(rec.counts.get("corrupt_stretches", 0))
    # Most mutants are read by the fast path (the rest go to DFReader: a flipped FMT, an index
    # stopped by a flipped type byte before any GPS, whose values then decide DFReader's walk).
    assert fast_ones >= 8 and sum(c > 0 for c in corrupt) >= 5, (fast_ones, corrupt)


def test_a_crc_failure_is_a_bad_frame_and_its_message_is_lost(tmp_path):
    from fault_injector.tlog import TlogWriter

    path = tmp_path / "crc.tlog"
    with TlogWriter(path) as w:
        for i in range(40):
            w.send(i, w.mav.raw_imu_encode(i * 10_000, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
    data = bytearray(path.read_bytes())
    frame = len(data) // 40
    data[5 * frame + 20] ^= 0x10  # inside the sixth frame's payload: its CRC no longer matches
    path.write_bytes(bytes(data))
    rec = compare(read_tlog, path)
    assert rec.counts["bad_data"] >= 1
    assert len(rec.of_kind("imu")[0]) == 39


def _busy_log(path, seed: int, frames: int = 1500) -> None:
    """A link with what makes order matter: two vehicles and a ground station interleaved, frames
    before the first boot time, reboots and replayed bursts, UNIX-time IMU stamps, GPS without a
    fix, several IMU and airspeed instances, names that are not triplex (or differ after a NUL),
    and the heartbeats and parameters that change what the air data is judged to be."""
    from fault_injector.tlog import TlogWriter

    rng = np.random.default_rng(seed)
    with TlogWriter(path) as w:
        senders = [w.mav, type(w.mav)(None, srcSystem=7, srcComponent=1), type(w.mav)(None, srcSystem=255)]
        boot_ms = {1: 50_000, 7: 90_000, 255: 0}

        def send(mav, message):
            w.mav = mav
            w.send(1.0, message)

        send(senders[2], senders[2].heartbeat_encode(6, 8, 0, 0, 4))  # a ground station first
        send(senders[0], senders[0].vfr_hud_encode(20.0, 21.0, 90, 50, 100.0, 0.0))  # no clock yet
        send(senders[1], senders[1].vfr_hud_encode(30.0, 30.0, 90, 50, 100.0, 0.0))  # nor a vehicle
        send(senders[1], senders[1].heartbeat_encode(1, 12, 0, 0, 4))
        send(senders[0], senders[0].attitude_encode(50_000, 0.1, 0.1, 0, 0, 0, 0))  # the vehicle: 1
        for frame in range(frames):
            kind = int(rng.integers(0, 16))
            # The ground station sends only heartbeats, parameters and VFR_HUD.
            mav = senders[
                int(rng.choice(3, p=[0.8, 0.15, 0.05])) if kind in (4, 13, 14) else int(rng.random() < 0.2)
            ]
            sys_id = mav.srcSystem
            u = rng.random()
            if (u < 0.004 or frame == frames // 2) and boot_ms[sys_id] > 40_000:
                boot_ms[sys_id] = int(rng.integers(0, 3_000))  # a reboot
            elif u < 0.01:
                boot_ms[sys_id] = max(0, boot_ms[sys_id] - int(rng.integers(0, 12_000)))  # a replay
            boot_ms[sys_id] += int(rng.integers(0, 80))
            ms = boot_ms[sys_id]
            us = ms * 1000 + int(rng.integers(0, 1000))
            a, b, c = (float(v) for v in rng.normal(0, 20, 3))
            i = int(rng.integers(0, 3))
            if kind == 0:
                send(
                    mav,
                    mav.raw_imu_encode(
                        us if rng.random() > 0.1 else 1_600_000_000_000_000 + us,
                        i,
                        2,
                        -1000,
                        3,
                        4,
                        5,
                        0,
                        0,
                        0,
                        i % 2,
                        20,
                    ),
                )
            elif kind == 1:
                send(mav, mav.highres_imu_encode(us, a, b, c, 0.1, 0.2, 0.3, 0, 0, 0, 0, 0, 0, 0, 0, i % 2))
            elif kind == 2:
                send(
                    mav,
                    (mav.scaled_imu_encode, mav.scaled_imu2_encode, mav.scaled_imu3_encode)[i](
                        ms, 1, 2, -999, 4, 5, 6, 0, 0, 0, 0
                    ),
                )
            elif kind == 3:
                send(mav, mav.attitude_encode(ms, a / 100, b / 100, 0, 0, 0, 0))
            elif kind == 4:
                ground = abs(a) if rng.random() < 0.5 else abs(b)
                send(mav, mav.vfr_hud_encode(abs(a), ground, 90, 50, 100.0, 0.0))
            elif kind == 5:
                send(mav, mav.airspeed_encode(i, abs(a), 1500, 3.5, 0))
            elif kind == 6:
                send(mav, mav.aoa_ssa_encode(us, a / 10, b / 10))
            elif kind == 7:
                name = (b"TAS1", b"AOA2", b"SSA3", b"RPM", b"TAS1\x00x", b"TASx")[int(rng.integers(0, 6))]
                send(mav, mav.named_value_float_encode(ms, name, a))
            elif kind == 8:
                send(mav, mav.scaled_pressure_encode(ms, 1013.25 + a, 1.0, 1500 + i, 0))
            elif kind == 9:
                send(
                    mav,
                    mav.global_position_int_encode(
                        ms, 450000000 + us % 1000, 7, 1234567, 0, 150, -250, 50, 0
                    ),
                )
            elif kind == 10:
                send(mav, mav.gps_raw_int_encode(us, i + 1, 450000000, 7, 1234567, 0, 0, 0, 0, 9))
            elif kind == 11:
                send(mav, mav.airspeed_autocal_encode(0, 0, 0, 0, 1.0 + abs(a) / 100, 2.0, 0, 0, 0, 0, 0, 0))
            elif kind == 12:
                send(mav, mav.extended_sys_state_encode(0, i))
            elif kind == 13:
                autopilot = (3, 12, 8)[i]  # ArduPilot, PX4, a component that is not an autopilot
                send(mav, mav.heartbeat_encode((1, 2, 20)[int(rng.integers(0, 3))], autopilot, 0, 0, 4))
            elif kind == 14:
                name = (b"ARSPD_TYPE", b"ARSPD_ENABLE", b"AIRSPEED_MIN", b"ARSPD_FBW_MIN")[i]
                send(
                    mav, mav.param_value_encode(name, float(int(rng.integers(0, 2)) * (i + 1) * 5), 9, 100, 1)
                )
            else:
                send(mav, mav.named_value_float_encode(ms, b"SSA1", b))


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_order_dependent_logic_reads_fast_as_pymavlink(tmp_path, seed):
    """The columnar path (types a column at a time, the clock and the vehicle worked out over the
    whole file) gives the Recording of pymavlink's message-by-message one."""
    path = tmp_path / "busy.tlog"
    _busy_log(path, seed)
    fast, slow = read_tlog(path), read_tlog(path, fast=False)
    assert_same(fast, slow)
    assert fast.system_id == slow.system_id == 1
    assert fast.counts["reboots"] >= 1 and fast.counts["other_system"] > 100
    assert fast.session_count == slow.session_count >= 2
    assert {c.estimate for c in fast.channels if c.label == "VFR_HUD"} == {
        c.estimate for c in slow.channels if c.label == "VFR_HUD"
    }


def test_collector_bulk_samples_follow_single_ones_in_order():
    from adsmon.core.recording import ChannelCollector

    c = ChannelCollector()
    append_t, append_v = c.appenders("imu", "A")
    append_t(1.0)
    append_v((1, 2, 3, 4, 5, 6))
    c.extend("imu", "A", [2.0, 3.0], np.arange(12).reshape(2, 6))
    append_t(4.0)  # the appenders stay valid after a bulk append
    append_v((6, 5, 4, 3, 2, 1))
    c.extend("eas", "B", np.array([9.0]), np.array([20.0]), priority=2, session=1)
    c.add("eas", "C", 5.0, 21.0)
    assert c.first_and_last("imu") == (1.0, 4.0)
    a, b, third = c.channels()
    assert (a.label, b.label, third.label) == ("A", "B", "C")
    assert a.t.tolist() == [1.0, 2.0, 3.0, 4.0] and a.values[:, 0].tolist() == [1, 0, 6, 6]
    assert (b.session, b.priority, b.values.shape) == (1, 2, (1, 1))


def test_a_clock_type_without_columns_is_read_frame_by_frame(tmp_path, monkeypatch):
    """A type whose char fields its class decodes otherwise has no columns (FrameTable.columns
    None): if its boot times set the clock, the whole file goes frame by frame, as pymavlink's."""
    path = tmp_path / "busy.tlog"
    _busy_log(path, 5)
    slow = read_tlog(path, fast=False)
    columns = fast_mavlink.FrameTable.columns
    monkeypatch.setattr(
        fast_mavlink.FrameTable,
        "columns",
        lambda self, mtype: None if mtype == "NAMED_VALUE_FLOAT" else columns(self, mtype),
    )
    assert_same(read_tlog(path), slow)


def _read_in_parts(path, monkeypatch):
    """``(whole, in parts, the Recordings handed out)``: a tlog read in one feed and in
    :data:`~adsmon.sources.mavlink.PART_ENDS` (lowered so that a short log is cut too)."""
    from adsmon.sources import mavlink

    monkeypatch.setattr(mavlink, "PARTS_MIN_FRAMES", 10)
    handed: list = []
    return read_tlog(path), read_tlog(path, on_part=handed.append), handed


@pytest.mark.parametrize("name", SAMPLES + TLOGS)
def test_tlogs_read_in_parts_as_in_one_feed(request, monkeypatch, name):
    """What an analysis filters while the rest is read comes from the Recordings of the parts read
    so far; the Recording at the end is the one of a single feed, bit for bit (real logs whole)."""
    from adsmon.sources.mavlink import PART_ENDS

    folder = ROOT / "logs" if name in SAMPLES else request.getfixturevalue("shared_logs")
    whole, parts, handed = _read_in_parts(folder / name, monkeypatch)
    assert_same(parts, whole)
    assert len(handed) == len(PART_ENDS)
    imu = [len(rec.of_kind("imu")[0].t) for rec in handed] + [len(whole.of_kind("imu")[0].t)]
    assert imu == sorted(imu) and imu[0] > 0 and imu[-2] < imu[-1], imu  # growing, never the whole


def test_fuzzed_tlogs_read_in_parts_as_in_one_feed(shared_logs, tmp_path, monkeypatch):
    """Cut, bit-flipped copies: the same frames lost and counted in parts as in one feed."""
    name = "alfa_2018-07-30-16-39-00_3_nofailure.tlog"
    rng = np.random.default_rng(zlib.crc32(name.encode()) + 1)
    read = 0
    for i, data in enumerate(_mutants((shared_logs / name).read_bytes(), rng, 8, 4 * TLOG_SLICE)):
        path = tmp_path / f"mutant{i}.tlog"
        path.write_bytes(data)
        try:
            whole, parts, _ = _read_in_parts(path, monkeypatch)
        except SourceError:
            continue
        assert_same(parts, whole)
        read += 1
    assert read >= 4
