"""Campaign throughput: prints ``run_steps_per_s`` (engine steps of every method over the whole
default campaign, divided by its wall time, flights already in the cache) on ``--workers``
processes and, as the baseline in the same run, the same campaign (the same scenarios, seeds,
flights and methods: the same work) on one process.

The wall time covers everything a campaign run does once its flights are flown: reading the cached
flights, sensor noise, triplex emulation and faults per seed, the methods (the engine's four by
default: the autopilot baselines are per-step Python), scoring. The flights are
flown first (timed apart: ``simulate_s``). Both runs must count the same engine steps (checked).
Usage: ``python benches/bench_evaluate.py [--seeds 50] [--workers 2]`` (at 50 seeds the one-process
run takes about twice the campaign's 2-3 minutes).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsmon.evaluate import AUTOPILOT_METHODS, METHODS, Campaign, prepare_flights, run_campaign  # noqa: E402

#: The engine's methods: the autopilot baselines (per-step Python) are left out, as in the README's
#: default campaign, unless asked for with --method.
ENGINE_METHODS = tuple(m for m in METHODS if m not in AUTOPILOT_METHODS)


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
    parser.add_argument("--method", action="append", help=f"[default: {', '.join(ENGINE_METHODS)}]")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        campaign = Campaign(
            seeds=tuple(range(1, args.seeds + 1)),
            workers=args.workers,
            cache_dir=cache,
            methods=tuple(args.method or ENGINE_METHODS),
        )
        t0 = time.perf_counter()
        flights = prepare_flights(campaign)
        print(f"simulate_s: {time.perf_counter() - t0:.1f} ({flights} flights, flown once and cached)")
        # Warm-up of the compiled kernels in this process (the workers load them from numba's cache).
        run_campaign(replace(campaign, seeds=(1,), workers=1, scenarios=("table1-1",), aircraft=("B747",)))
        base_rate, base_steps, base_wall = throughput(replace(campaign, workers=1))
        rate, steps, wall = throughput(campaign)
        if steps != base_steps:
            raise SystemExit(f"bench_evaluate: the runs did different work ({steps} != {base_steps} steps)")
    print(f"baseline_one_process_steps_per_s: {base_rate:,.0f} ({base_steps:,} steps in {base_wall:.1f} s)")
    print(f"campaign: {steps:,} engine steps in {wall:.1f} s ({args.workers} workers, {args.seeds} seeds)")
    print(f"run_steps_per_s: {rate:,.0f}")
    print(f"ratio_to_one_process: {rate / base_rate:.2f}")


if __name__ == "__main__":
    main()
