"""Bad input: one-line errors or counted rejections, never a traceback, never a hang (fuzzed)."""

from __future__ import annotations

import time
import zlib

import numpy as np
import pytest

from adsmon.core.assemble import NotMonitorableError, assemble
from adsmon.sources import SourceError, read_log
from fault_injector.tlog import TlogWriter

EXPECTED = (SourceError, NotMonitorableError)


def one_line_failure(path):
    with pytest.raises(EXPECTED) as info:
        assemble(read_log(path))
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def test_missing_file(tmp_path):
    assert "no such file" in one_line_failure(tmp_path / "nope.tlog")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.bin"
    path.write_bytes(b"")
    assert "empty file" in one_line_failure(path)


def test_folder(tmp_path):
    assert "folder" in one_line_failure(tmp_path)


def test_not_a_log(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello, this is not telemetry\n" * 10)
    assert "not a log adsmon can read" in one_line_failure(path)


def test_garbage_with_a_log_name_is_not_a_log(tmp_path):
    path = tmp_path / "garbage.tlog"
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    assert "not a MAVLink telemetry log" in one_line_failure(path)


def test_text_with_a_log_name_is_not_a_log(tmp_path):
    path = tmp_path / "notes.tlog"
    path.write_text("hello, this is not telemetry\n" * 100)
    assert "not a MAVLink telemetry log (0 valid messages" in one_line_failure(path)


@pytest.mark.parametrize("suffix", [".tlog", ".bin", ".ulg"])
def test_a_few_bytes_are_a_truncated_file(tmp_path, suffix):
    path = tmp_path / f"three{suffix}"
    path.write_bytes(b"\xfe\x09\x00")
    assert "truncated: 3 bytes" in one_line_failure(path)


def test_a_corrupt_dataflash_log_is_read_silently_and_its_losses_counted(shared_logs, tmp_path, capfd):
    data = bytearray((shared_logs / "ardupilot_plane_sitl_flight_simtruth.bin").read_bytes())
    rng = np.random.default_rng(1)
    for _ in range(200):
        data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
    path = tmp_path / "flipped.bin"
    path.write_bytes(bytes(data))
    rec = read_log(path)
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # pymavlink's compiled indexer printed a line per bad byte
    assert rec.counts["corrupt_stretches"] > 100


def test_log_without_needed_messages(tmp_path):
    path = tmp_path / "heartbeats.tlog"
    with TlogWriter(path) as w:
        for i in range(10):
            w.send(i, w.mav.heartbeat_encode(1, 3, 0, 0, 4))
    assert "no IMU data" in one_line_failure(path)


def small_tlog(path, nan_at=-1):
    with TlogWriter(path) as w:
        for i in range(50):
            w.send(i, w.mav.raw_imu_encode(i * 10_000, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
            w.send(i, w.mav.attitude_encode(i * 10, float("nan") if i == nan_at else 0.0, 0.0, 0, 0, 0, 0))
            w.send(i, w.mav.vfr_hud_encode(20.0, 19.0, 0, 0, 0, 0))


def test_crc_failures_are_counted(tmp_path):
    path = tmp_path / "bad.tlog"
    small_tlog(path)
    data = bytearray(path.read_bytes())
    for offset in range(200, len(data), 700):  # corrupt a few packets
        data[offset] ^= 0xFF
    path.write_bytes(bytes(data))
    rec = read_log(path)
    assert rec.counts.get("bad_data", 0) > 0
    assert assemble(rec).counts["imu"] < 50  # corrupted packets are lost, and said so in counts


def test_nan_fields_reach_the_engine_which_rejects_and_counts_them(tmp_path):
    from adsmon.core.engine import FdiEngine

    path = tmp_path / "nan.tlog"
    small_tlog(path, nan_at=7)
    a = assemble(read_log(path))
    engine = FdiEngine(a.layout)
    engine.run(a.batch)
    assert engine.counts["rejected_attitude"] == 1


def _mutants(source: bytes, rng: np.random.Generator, n: int):
    for _ in range(n):
        length = int(rng.integers(0, min(len(source), 160_000)))
        data = bytearray(source[:length])
        for _ in range(int(rng.integers(0, 40))):
            if data:
                data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
        yield bytes(data)


@pytest.mark.parametrize(
    ("name", "suffix", "count"),
    [
        ("alfa_2018-07-30-17-36-35.tlog", ".tlog", 80),
        ("ardupilot_plane_sitl_flight_simtruth.bin", ".bin", 80),
        ("px4_vtol_cubeorange_ground_airspeed.ulg", ".ulg", 50),
    ],
)
def test_fuzzed_real_logs_never_escape_or_hang(shared_logs, tmp_path, name, suffix, count):
    """Randomly truncated and bit-flipped copies of real logs (210 in all)."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    source = (shared_logs / name).read_bytes()
    worst = 0.0
    outcomes = {"read": 0, "refused": 0}
    for i, data in enumerate(_mutants(source, rng, count)):
        path = tmp_path / f"mutant{i}{suffix}"
        path.write_bytes(data)
        start = time.process_time()  # CPU, not wall time: the machine may be busy
        try:
            assemble(read_log(path))
            outcomes["read"] += 1
        except EXPECTED as exc:
            assert "\n" not in str(exc)
            outcomes["refused"] += 1
        worst = max(worst, time.process_time() - start)
        path.unlink()
    assert worst < 10.0, f"slowest mutant took {worst:.1f} s of CPU"
    assert outcomes["read"] > 0


def test_stream_messages_slightly_out_of_order_are_reordered_late_ones_dropped(tmp_path):
    path = tmp_path / "order.tlog"
    stamps_ms = [0, 10, 30, 20, 40, 50, 60, 70, 80, 90, 100, 2000, 2010, 500, 2020]  # 500: 1.5 s late
    with TlogWriter(path) as w:
        for i, ms in enumerate(stamps_ms):
            w.send(i, w.mav.raw_imu_encode(ms * 1000, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
            w.send(i, w.mav.attitude_encode(ms, 0.0, 0.0, 0, 0, 0, 0))
            w.send(i, w.mav.vfr_hud_encode(20.0, 19.0, 0, 0, 0, 0))
    a = assemble(read_log(path))
    assert a.counts["reordered_imu"] == 2  # 30 and 20 swapped back
    assert a.counts["dropped_imu_late"] == 1 and a.counts["dropped_attitude_late"] == 1
    assert np.all(np.diff(a.batch.t) > 0) and 0.5 not in a.batch.t
