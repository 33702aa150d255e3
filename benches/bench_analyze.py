"""Post-flight analysis speed: ``adsmon analyze --save --report`` on a 30-minute simulated log,
against only reading its samples (read + assemble), in the same run. Prints ``analyze_over_read``.

The two are timed in turn ``--repeats`` times and each one's fastest run is kept: on a shared
machine one slow run (another process, a page cache still cold) would otherwise decide the figure.

Usage: ``python benches/bench_analyze.py [--minutes 30] [--repeats 3]`` (simulates the log into a
temp folder).
"""

from __future__ import annotations

import argparse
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
    parser.add_argument("--repeats", type=int, default=3)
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
        read_s, analyze_s = [], []
        for _ in range(args.repeats):
            start = time.perf_counter()
            steps = len(assemble(read_log(log)).batch)
            read_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            report = analyze_log(
                log, sinks=[RerunSink(save=Path(tmp) / "long.rrd")], report_path=Path(tmp) / "long.json"
            )
            analyze_s.append(time.perf_counter() - start)
        rrd_mb = (Path(tmp) / "long.rrd").stat().st_size / 1e6
    print(f"read_s, each run: {', '.join(f'{s:.1f}' for s in read_s)}")
    print(f"analyze_s, each run: {', '.join(f'{s:.1f}' for s in analyze_s)}")
    read_s, analyze_s = min(read_s), min(analyze_s)
    print(f"steps: {steps}; isolations: {len(report['isolations'])}; rrd: {rrd_mb:.0f} MB")
    print(f"read_s: {read_s:.1f}")
    print(f"analyze_s: {analyze_s:.1f}")
    print(f"analyze_over_read: {analyze_s / read_s:.2f}")


if __name__ == "__main__":
    main()
