"""The detection-quality campaign: simulated flights x scenarios x seeds, every method, scored.

Library only (``adsmon evaluate`` is its command). A flight is simulated once per (aircraft,
manoeuvre, seconds) and reused for every seed and scenario: the seed draws the sensor noise and the
faults, not the trajectory. Each run is scored with :func:`adsmon.core.score.score`.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .core.baselines import MedianVoter
from .core.engine import FdiEngine, PlainEkf
from .core.score import score
from .core.types import ProbeLayout, StepBatch

METHODS = {"adaptive-ekf": FdiEngine, "plain-ekf": PlainEkf, "median-voter": MedianVoter}


@dataclass(frozen=True)
class Campaign:
    """What to run. ``quick`` is the paper's Table 1 and a fault-free pitch manoeuvre, 2 seeds."""

    scenarios: tuple[str, ...] = ("table1-1", "table1-2", "table1-3", "table1-4", "perpignan", "none")
    seeds: tuple[int, ...] = (1, 2)
    aircraft: str = "B747"
    seconds: float = 60.0
    imu_rate_hz: float = 50.0
    air_rate_hz: float = 25.0
    fault_at_s: float = 20.0
    methods: tuple[str, ...] = tuple(METHODS)


@dataclass
class Row:
    """One method on one scenario, over the seeds."""

    method: str
    scenario: str
    flights: int = 0
    flight_hours: float = 0.0
    faults: int = 0
    detected: int = 0
    delays: list[float] = field(default_factory=list)
    false_alarms: int = 0
    flights_with_alarm: int = 0
    correct: int = 0
    variables: int = 0
    steps: int = 0


@lru_cache(maxsize=16)
def _flight(aircraft: str, manoeuvre: str, seconds: float, rate_hz: float):
    from fault_injector.simulate import FlightSpec, simulate

    return simulate(FlightSpec(aircraft=aircraft, seconds=seconds, manoeuvre=manoeuvre, rate_hz=rate_hz))


def flight_batch(
    campaign: Campaign, scenario: str, seed: int
) -> tuple[StepBatch, ProbeLayout, dict, np.ndarray]:
    """Engine steps of one simulated flight with a scenario's faults, its manifest and its truth."""
    from fault_injector.flightlog import BOOT_OFFSET_S, SensorSuite, manifest, simulated_flight_streams
    from fault_injector.scenarios import load_scenario
    from fault_injector.triplex import TriplexConfig

    manoeuvre = "pitch" if scenario in ("perpignan", "none") else "cruise"
    flight = _flight(campaign.aircraft, manoeuvre, campaign.seconds, campaign.imu_rate_hz)
    onset = BOOT_OFFSET_S + (5.0 if scenario == "perpignan" else campaign.fault_at_s)
    _, faults = load_scenario(scenario, onset)
    streams, truth = simulated_flight_streams(
        flight, faults, seed, SensorSuite(air_rate_hz=campaign.air_rate_hz), TriplexConfig()
    )
    t = streams.t_imu
    columns, fresh_cols = [], []
    for name in ("tas", "alpha", "beta"):
        t_air, values, present = streams.probes[name]
        idx = np.searchsorted(t, t_air - 1e-9)
        for p in range(values.shape[0]):
            col, fresh = np.full(len(t), np.nan), np.zeros(len(t), dtype=bool)
            col[idx], fresh[idx] = values[p], present[p]
            columns.append(col)
            fresh_cols.append(fresh)
    batch = StepBatch(
        t,
        streams.imu,
        streams.attitude[:, :2],
        np.ones(len(t), bool),
        np.stack(columns, 1),
        np.stack(fresh_cols, 1),
        np.full(len(t), flight.gravity),
    )
    return batch, ProbeLayout((3, 3, 3)), manifest(seed, faults), truth


def run_campaign(campaign: Campaign) -> list[Row]:
    """Every method on every scenario and seed; one :class:`Row` per (method, scenario)."""
    rows = {(m, s): Row(m, s) for m in campaign.methods for s in campaign.scenarios}
    for scenario in campaign.scenarios:
        for seed in campaign.seeds:
            batch, layout, truth_manifest, _ = flight_batch(campaign, scenario, seed)
            hours = float(batch.t[-1] - batch.t[0]) / 3600.0
            for method in campaign.methods:
                out = METHODS[method](layout).run(batch)
                events = [e.as_dict() for e in out.events]
                s = score(truth_manifest, events, float(batch.t[-1]))
                row = rows[(method, scenario)]
                row.flights += 1
                row.flight_hours += hours
                row.steps += len(batch)
                row.faults += len(s["faults"])
                row.detected += sum(f["detected"] for f in s["faults"])
                row.delays += [f["delay_s"] for f in s["faults"] if f["detected"]]
                row.false_alarms += len(s["false_alarms"])
                row.flights_with_alarm += bool(s["false_alarms"])
                row.correct += sum(s["correct_isolation"].values())
                row.variables += len(s["correct_isolation"])
    return list(rows.values())


def markdown_table(rows: list[Row]) -> str:
    """The campaign as a markdown table."""
    head = (
        "| method | scenario | flights | detected | MDR | median delay s | FAR /h | flights with alarm "
        "| correct isolation |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        mdr = f"{1 - r.detected / r.faults:.0%}" if r.faults else "-"
        delay = f"{statistics.median(r.delays):.2f}" if r.delays else "-"
        correct = f"{r.correct / r.variables:.0%}" if r.variables else "-"
        lines.append(
            f"| {r.method} | {r.scenario} | {r.flights} | {r.detected}/{r.faults} | {mdr} | {delay} "
            f"| {r.false_alarms / r.flight_hours:.0f} | {r.flights_with_alarm}/{r.flights} | {correct} |"
        )
    return "\n".join(lines)
