"""Campaign throughput: prints ``run_steps_per_s`` (engine steps of every method over the whole
default campaign, divided by its wall time, flights already in the cache) and, as the baseline in
the same run, the same figure for one process on a slice of the campaign.

The wall time covers everything a campaign run does once its flights are flown: reading the cached
flights, sensor noise, triplex emulation and faults per seed, the three methods, scoring. The
flights are flown first (timed apart: ``simulate_s``). Usage:
``python benches/bench_evaluate.py [--seeds 50] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsmon.evaluate import Campaign, prepare_flights, run_campaign  # noqa: E402


def throughput(campaign: Campaign) -> tuple[float, int, float]:
    t0 = time.perf_counter()
    rows = run_campaign(campaign)
    wall = time.perf_counter() - t0
    steps = sum(r.steps for r in rows)
    return steps / wall, steps, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        campaign = Campaign(seeds=tuple(range(1, args.seeds + 1)), workers=args.workers, cache_dir=cache)
        t0 = time.perf_counter()
        flights = prepare_flights(campaign)
        print(f"simulate_s: {time.perf_counter() - t0:.1f} ({flights} flights, flown once and cached)")
        # Warm-up of the compiled kernels in this process (the workers load them from numba's cache).
        run_campaign(replace(campaign, seeds=(1,), workers=1, scenarios=("table1-1",), aircraft=("B747",)))
        baseline = replace(campaign, seeds=tuple(range(1, max(2, args.seeds // 10) + 1)), workers=1)
        base_rate, base_steps, base_wall = throughput(baseline)
        rate, steps, wall = throughput(campaign)
    print(f"baseline_one_process_steps_per_s: {base_rate:,.0f} ({base_steps:,} steps in {base_wall:.1f} s)")
    print(f"campaign: {steps:,} engine steps in {wall:.1f} s ({args.workers} workers, {args.seeds} seeds)")
    print(f"run_steps_per_s: {rate:,.0f}")
    print(f"ratio_to_one_process: {rate / base_rate:.2f}")


if __name__ == "__main__":
    main()
