"""Engine speed: median microseconds per IMU step, compiled kernel against the numpy reference.

3 probes on each of tas/alpha/beta, all updating every step, attitude every step (the heaviest
case). Prints ``engine_step_us``, ``reference_step_us`` and their ratio, measured in this run, and
``wind_step_us``: the pitot-only wind model on the same steps' three airspeed probes with a ground
velocity every step.
Usage: ``python benches/bench_engine.py [--steps N] [--repeats R] [--wind-only]``
(``--wind-only``: the wind model's figure alone, a few seconds a run, for comparing in turn).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from adsmon.core.engine import FdiEngine
from adsmon.core.reference import ReferenceEngine
from adsmon.core.types import ProbeLayout, StepBatch
from adsmon.core.wind import WindEkf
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
    parser.add_argument("--wind-only", action="store_true", help="the wind model's figure alone")
    args = parser.parse_args()
    layout = ProbeLayout((3, 3, 3))
    batch, _ = flight_batch(pitch_manoeuvre(), args.steps / 100.0, layout=layout, seed=1)
    if not args.wind_only:
        FdiEngine(layout).run(batch.slice(0, 100))  # compile (or load the cache) outside the timing
        fast = per_step_us(lambda: FdiEngine(layout), batch, args.repeats)
        ref_batch = batch.slice(0, min(len(batch), 5_000))
        slow = per_step_us(lambda: ReferenceEngine(layout), ref_batch, 3)
        print(f"steps: {len(batch)} (reference: {len(ref_batch)})")
        print(f"engine_step_us: {fast:.2f}")
        print(f"reference_step_us: {slow:.1f}")
        print(f"speedup_over_reference: {slow / fast:.0f}")
    pitot = ProbeLayout((3, 0, 0))
    # Ground velocity: the true airspeed along north, no wind (the model's own world).
    velocity = np.zeros((len(batch), 3))
    velocity[:, 0] = batch.probes[:, 0]
    pitot_batch = StepBatch(
        batch.t, batch.imu, batch.attitude, batch.attitude_fresh, batch.probes[:, :3],
        batch.probes_fresh[:, :3], batch.gravity, velocity,
    )  # fmt: skip
    WindEkf(pitot).run(pitot_batch.slice(0, 100))
    wind = per_step_us(lambda: WindEkf(pitot), pitot_batch, args.repeats)
    print(f"wind_step_us: {wind:.2f}")


if __name__ == "__main__":
    main()
