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
