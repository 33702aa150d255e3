"""Post-flight analysis speed: ``adsmon analyze --save --report`` on a 30-minute simulated log,
against only reading its samples (read + assemble), in the same run. Prints ``analyze_over_read``.

Also timed in turn: the same analysis without filtering while the log is still read
(``filter_while_reading=False``, as before session 12; ``plain_over_read``), and each run's
process CPU time (all threads), which says what the overlap costs. The three are run in turn
``--repeats`` times. ``analyze_over_read`` is the median over the rounds of each round's analysis
against that round's read (runs seconds apart see the same machine; this shared VM's speed moves
by half over tens of seconds); ``fastest_over_fastest`` sets each one's fastest run against the
other's, as the bench printed before session 12.

Usage: ``python benches/bench_analyze.py [--minutes 30] [--repeats 5]`` (simulates the log into a
temp folder).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsmon.core.assemble import assemble  # noqa: E402
from adsmon.service import analyze_log, warm_up
from adsmon.sinks.rerun import RerunSink
from adsmon.sources import read_log
from tests.replay import simulated_tlog  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "long.tlog"
        start = time.perf_counter()
        simulated_tlog(log, args.minutes * 60, 100, 50, scenario="table1-2")
        print(
            f"simulated {args.minutes:g} min: {log.stat().st_size / 1e6:.0f} MB "
            f"in {time.perf_counter() - start:.0f} s"
        )
        warm_up()
        wall: dict[str, list[float]] = {"read": [], "analyze": [], "plain": []}
        cpu: dict[str, list[float]] = {name: [] for name in wall}
        for _ in range(args.repeats):
            for name in wall:
                start, start_cpu = time.perf_counter(), time.process_time()
                if name == "read":
                    steps = len(assemble(read_log(log)).batch)
                else:
                    report = analyze_log(
                        log,
                        sinks=[RerunSink(save=Path(tmp) / "long.rrd")],
                        report_path=Path(tmp) / "long.json",
                        filter_while_reading=name == "analyze",
                    )
                wall[name].append(time.perf_counter() - start)
                cpu[name].append(time.process_time() - start_cpu)
        rrd_mb = (Path(tmp) / "long.rrd").stat().st_size / 1e6
    for name in wall:
        print(f"{name}_s, each run: {', '.join(f'{s:.1f}' for s in wall[name])}")
        print(f"{name}_cpu_s, each run: {', '.join(f'{s:.1f}' for s in cpu[name])}")
    best = {name: min(times) for name, times in wall.items()}
    paired = {
        name: statistics.median(a / r for a, r in zip(wall[name], wall["read"], strict=True))
        for name in ("analyze", "plain")
    }
    print(f"steps: {steps}; isolations: {len(report['isolations'])}; rrd: {rrd_mb:.0f} MB")
    print(f"read_s: {best['read']:.1f}")
    print(f"analyze_s: {best['analyze']:.1f}")
    print(f"plain_s: {best['plain']:.1f}")
    fastest = {name: best[name] / best["read"] for name in ("analyze", "plain")}
    print(f"fastest_over_fastest: analyze {fastest['analyze']:.2f}, plain {fastest['plain']:.2f}")
    print(f"plain_over_read: {paired['plain']:.2f}")
    print(f"analyze_over_read: {paired['analyze']:.2f}")


if __name__ == "__main__":
    main()
