"""Reading speed: all engine samples of a log, against a plain pymavlink/pyulog loop that only
decodes the same messages, in the same run. Prints ``read_over_parse`` per format and the worst.

Then the fast tlog and dataflash readers against pymavlink on the same file, in the same run:
``read_speedup_over_pymavlink`` is the worst format's plain pymavlink loop time over the fast
``read_log`` time (medians of interleaved runs; against adsmon's own pymavlink path too). The
first call's cost (numba loading its cached scanner, or compiling it with an empty cache) is
printed apart: the medians are the steady state.

Usage: ``python benches/bench_sources.py [--repeats R]`` (reads ../shared/flightlogs).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import time
from pathlib import Path

from pymavlink import DFReader, mavutil
from pyulog import ULog

from adsmon.core.assemble import assemble
from adsmon.sources import read_log
from adsmon.sources.adapter import DATAFLASH_TYPES, ULOG_TOPICS
from adsmon.sources.dataflash import read_dataflash
from adsmon.sources.mavlink import READ_TYPES, read_tlog

LOGS = Path(__file__).resolve().parents[2] / "shared" / "flightlogs"
CASES = {
    "tlog": "alfa_2018-07-30-17-36-35.tlog",
    "dataflash": "ardupilot_plane_sitl_flight_simtruth.bin",
    "ulog": "px4_fw_ground_airspeed_corrupt_fixture.ulg",
}


def plain_tlog(path: Path) -> int:
    log = mavutil.mavlogfile(str(path), robust_parsing=True)
    types, n = set(READ_TYPES), 0
    while log.recv_match(type=types) is not None:
        n += 1
    return n


def plain_dataflash(path: Path) -> int:
    reader = DFReader.DFReader_binary(str(path))
    types, n = set(DATAFLASH_TYPES), 0
    while reader.recv_match(type=types, strict=True) is not None:
        n += 1
    return n


def plain_ulog(path: Path) -> int:
    with contextlib.redirect_stdout(io.StringIO()):
        ulog = ULog(str(path), message_name_filter_list=list(ULOG_TOPICS), disable_str_exceptions=True)
    return len(ulog.data_list)


def ours(path: Path) -> int:
    return len(assemble(read_log(path)).batch)


def median_pair_s(base, mine, path: Path, repeats: int) -> tuple[float, float]:
    """Median times of the two readers, run in turn (so that a slow spell of the machine hits both)."""
    return tuple(median_times_s((base, mine), path, repeats))


def median_times_s(readers, path: Path, repeats: int) -> list[float]:
    """Median time of each reader, all run in turn ``repeats`` times."""
    times: list[list[float]] = [[] for _ in readers]
    for _ in range(repeats):
        for fn, out in zip(readers, times, strict=True):
            start = time.perf_counter()
            fn(path)
            out.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


def fast_read(path: Path) -> int:
    return len(read_log(path).channels)


def slow_tlog(path: Path) -> int:
    return len(read_tlog(path, fast=False).channels)


def slow_dataflash(path: Path) -> int:
    return len(read_dataflash(path, fast=False).channels)


def first_calls_s() -> dict[str, float]:
    """The first fast read of each format in this process (numba's cache loaded, or a compile)."""
    out = {}
    for fmt in ("tlog", "dataflash"):
        start = time.perf_counter()
        fast_read(LOGS / CASES[fmt])
        out[fmt] = time.perf_counter() - start
    return out


def speedups(repeats: int, first_s: dict[str, float]) -> None:
    """The fast readers against pymavlink on the same files."""
    plain = {"tlog": plain_tlog, "dataflash": plain_dataflash}
    slow = {"tlog": slow_tlog, "dataflash": slow_dataflash}
    worst = float("inf")
    for fmt in ("tlog", "dataflash"):
        path = LOGS / CASES[fmt]
        first = first_s[fmt]
        base, old, mine = median_times_s((plain[fmt], slow[fmt], fast_read), path, repeats)
        worst = min(worst, base / mine)
        print(
            f"{fmt}: {path.name}: first fast read {first * 1e3:.0f} ms; plain pymavlink {base * 1e3:.0f} ms, "
            f"adsmon via pymavlink {old * 1e3:.0f} ms, fast {mine * 1e3:.1f} ms: "
            f"x{base / mine:.1f} over pymavlink, x{old / mine:.1f} over adsmon's pymavlink path"
        )
    print(f"read_speedup_over_pymavlink: {worst:.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    first_s = first_calls_s()
    plain = {"tlog": plain_tlog, "dataflash": plain_dataflash, "ulog": plain_ulog}
    worst = 0.0
    for fmt, name in CASES.items():
        path = LOGS / name
        ours(path)  # warm the file cache and imports
        base, mine = median_pair_s(plain[fmt], ours, path, args.repeats)
        ratio = mine / base
        worst = max(worst, ratio)
        print(f"{fmt}: {name}: plain {base * 1e3:.0f} ms, adsmon {mine * 1e3:.0f} ms, ratio {ratio:.2f}")
    print(f"read_over_parse: {worst:.2f}")
    speedups(args.repeats, first_s)


if __name__ == "__main__":
    main()
