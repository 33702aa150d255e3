"""Post-flight analysis speed: ``adsmon analyze --save --report`` on a 30-minute simulated log,
against only reading its samples (read + assemble), in the same run. Prints ``analyze_over_read``.

Usage: ``python benches/bench_analyze.py [--minutes 30]`` (simulates the log into a temp folder).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from adsmon.core.assemble import assemble
from adsmon.service import analyze_log, warm_up
from adsmon.sinks.rerun import RerunSink
from adsmon.sources import read_log


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "long.tlog"
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "fault_injector",
                "simulate",
                "--aircraft",
                "B747",
                "--scenario",
                "table1-2",
                "--seconds",
                str(args.minutes * 60),
                "--imu-rate",
                "100",
                "--air-rate",
                "50",
                "--out",
                str(log),
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        print(
            f"simulated {args.minutes:g} min: {log.stat().st_size / 1e6:.0f} MB "
            f"in {time.perf_counter() - start:.0f} s"
        )
        warm_up()
        start = time.perf_counter()
        steps = len(assemble(read_log(log)).batch)
        read_s = time.perf_counter() - start
        start = time.perf_counter()
        report = analyze_log(
            log, sinks=[RerunSink(save=Path(tmp) / "long.rrd")], report_path=Path(tmp) / "long.json"
        )
        analyze_s = time.perf_counter() - start
        rrd_mb = (Path(tmp) / "long.rrd").stat().st_size / 1e6
    print(f"steps: {steps}; isolations: {len(report['isolations'])}; rrd: {rrd_mb:.0f} MB")
    print(f"read_s: {read_s:.1f}")
    print(f"analyze_s: {analyze_s:.1f}")
    print(f"analyze_over_read: {analyze_s / read_s:.2f}")


if __name__ == "__main__":
    main()
