"""Reading speed: all engine samples of a log, against a plain pymavlink/pyulog loop that only
decodes the same messages, in the same run. Prints ``read_over_parse`` per format and the worst.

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
from adsmon.sources.mavlink import READ_TYPES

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
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for fn, out in ((base, times[0]), (mine, times[1])):
            start = time.perf_counter()
            fn(path)
            out.append(time.perf_counter() - start)
    return statistics.median(times[0]), statistics.median(times[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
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


if __name__ == "__main__":
    main()
