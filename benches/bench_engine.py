"""Engine speed: median microseconds per IMU step, compiled kernel against the numpy reference.

3 probes on each of tas/alpha/beta, all updating every step, attitude every step (the heaviest
case). Prints ``engine_step_us``, ``reference_step_us`` and their ratio, measured in this run.
Usage: ``python benches/bench_engine.py [--steps N] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

from adsmon.core.engine import FdiEngine
from adsmon.core.reference import ReferenceEngine
from adsmon.core.types import ProbeLayout
from adsmon.synthetic import flight_batch, pitch_manoeuvre


def per_step_us(make, batch, repeats: int) -> float:
    """Median over ``repeats`` runs of (run time / steps), in microseconds."""
    samples = []
    for _ in range(repeats):
        engine = make()
        start = time.perf_counter()
        engine.run(batch)
        samples.append((time.perf_counter() - start) / len(batch) * 1e6)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    layout = ProbeLayout((3, 3, 3))
    batch, _ = flight_batch(pitch_manoeuvre(), args.steps / 100.0, layout=layout, seed=1)
    FdiEngine(layout).run(batch.slice(0, 100))  # compile (or load the cache) outside the timing
    fast = per_step_us(lambda: FdiEngine(layout), batch, args.repeats)
    ref_batch = batch.slice(0, min(len(batch), 5_000))
    slow = per_step_us(lambda: ReferenceEngine(layout), ref_batch, 3)
    print(f"steps: {len(batch)} (reference: {len(ref_batch)})")
    print(f"engine_step_us: {fast:.2f}")
    print(f"reference_step_us: {slow:.1f}")
    print(f"speedup_over_reference: {slow / fast:.0f}")


if __name__ == "__main__":
    main()
