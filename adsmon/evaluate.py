"""The detection-quality campaign: flights x scenarios x seeds, every method, scored.

Library only (``adsmon evaluate`` is its command). A simulated flight is a pure function of its
parameters (aircraft, manoeuvre, wind, turbulence, length): it is flown once, kept on disk by those
parameters (:func:`fault_injector.simulate.simulate_cached`) and reused for every seed and scenario;
the seed draws the sensor noise, the faulty probes, the faulty variable where a scenario leaves it
open, and the onset time. Real logs are read once per worker and triplex-emulated per seed with the
injector. Each run is scored with :func:`adsmon.core.score.score` (DESIGN.md's rules).

Work is split by flight into tasks that run in a process pool (one flight's seeds stay together so
that each worker reads or flies each flight at most once).
"""

from __future__ import annotations

import concurrent.futures
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from .core.baselines import MedianVoter
from .core.config import MONITORED, EngineConfig
from .core.engine import FdiEngine, PlainEkf
from .core.models import engine_for
from .core.score import score
from .core.types import ProbeLayout, StepBatch

#: The methods compared (each runs on the flight's model, see :func:`_engine`).
METHODS = (FdiEngine.name, PlainEkf.name, MedianVoter.name)

#: Maximum detection time per fault type (s), the t_max of the paper's DTP = t_detect / t_max. Fast
#: faults within 2 s (a voter's 1 s confirmation and a window); a bias or spikes within 5 s; a stuck
#: vane within 10 s (it only shows when the angle moves); a slow drift within 30 s.
T_MAX_S = {
    "oscillation": 2.0,
    "runaway": 2.0,
    "noise": 2.0,
    "bias": 5.0,
    "scale": 5.0,
    "spikes": 5.0,
    "dropout": 2.0,
    "stuck": 10.0,
    "drift": 30.0,
}


@dataclass(frozen=True)
class FaultTemplate:
    """A fault to draw per seed.

    Attributes
    ----------
    type : str
        A fault type of :data:`fault_injector.faults.FAULT_TYPES`.
    variable : str or None
        None: drawn per seed among the flight's monitored variables.
    probes : int
        How many probes of the variable fail (drawn per seed); 0 for a common-mode fault on all.
    amplitude : float
        Fraction of the operational range.
    params : tuple of (name, value)
        Type-specific parameters (``frequency_hz``, ``ramp_s``, ``over_s``, ``rate_hz``).
    """

    type: str
    variable: str | None = None
    probes: int = 1
    amplitude: float = 0.0
    params: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class Scenario:
    """Faults and the flight they happen in.

    Attributes
    ----------
    name : str
    faults : tuple of FaultTemplate
        Empty for a fault-free flight.
    manoeuvre, turbulence : str
        Of the simulated flight (see :class:`fault_injector.simulate.FlightSpec`).
    wind_m_s : tuple of float
        Constant wind (north, east), m/s.
    settle_s : float
        Flown before the recording starts (a wind that has been blowing, not a step gust).
    onset_s : tuple of float
        Onset drawn uniformly in this range, s after the start of a simulated flight; on real logs
        the same fractions of the log's length (of 60 s) are used.
    """

    name: str
    faults: tuple[FaultTemplate, ...] = ()
    manoeuvre: str = "cruise"
    turbulence: str = "none"
    wind_m_s: tuple[float, float] = (0.0, 0.0)
    settle_s: float = 0.0
    onset_s: tuple[float, float] = (15.0, 35.0)

    @property
    def fault_free(self) -> bool:
        return not self.faults


def _pair(type_: str, variable: str, amplitude: float = 0.0, **params: float) -> FaultTemplate:
    return FaultTemplate(type_, variable, 2, amplitude, tuple(params.items()))


def _one(type_: str, amplitude: float = 0.0, **params: float) -> FaultTemplate:
    return FaultTemplate(type_, None, 1, amplitude, tuple(params.items()))


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("table1-1", (_pair("oscillation", "alpha", 0.03, frequency_hz=0.5),)),
        Scenario("table1-2", (_pair("runaway", "beta", 0.33, ramp_s=1.0),)),
        Scenario("table1-3", (_pair("noise", "tas", 0.03),)),
        Scenario(
            "table1-4",
            (
                _pair("oscillation", "alpha", 0.04, frequency_hz=0.5),
                _pair("oscillation", "tas", 0.04, frequency_hz=0.5),
            ),
        ),
        # The vanes freeze in cruise, a few seconds before the pitch manoeuvre (at 10 s) moves alpha.
        Scenario("perpignan", (_pair("stuck", "alpha"),), manoeuvre="pitch", onset_s=(3.0, 8.0)),
        Scenario("bias-1pct", (_one("bias", 0.01),)),
        Scenario("bias-3pct", (_one("bias", 0.03),)),
        Scenario("drift", (_one("drift", 0.03, over_s=20.0),)),
        Scenario("spikes", (_one("spikes", 0.05, rate_hz=2.0),)),
        Scenario("dropout", (_one("dropout"),)),
        Scenario("triple-pitot", (FaultTemplate("runaway", "tas", 0, -0.10, (("ramp_s", 30.0),)),)),
        Scenario("none"),
        Scenario("clean-pitch", manoeuvre="pitch"),
        Scenario("clean-roll-doublet", manoeuvre="roll-doublet"),
        Scenario("clean-wind", wind_m_s=(15.0, -10.0), settle_s=30.0),
        Scenario("clean-turbulence-light", turbulence="light"),
        Scenario("clean-turbulence-moderate", turbulence="moderate"),
        Scenario("clean-turbulence-severe", turbulence="severe"),
    )
}

QUICK_SCENARIOS = ("table1-1", "table1-2", "table1-3", "table1-4", "perpignan", "clean-pitch")


@dataclass(frozen=True)
class Campaign:
    """What to run (everything a result depends on, so a campaign is reproducible from it).

    Attributes
    ----------
    scenarios : tuple of str
        Names in :data:`SCENARIOS`.
    seeds : tuple of int
    aircraft : tuple of str
        Simulated aircraft (JSBSim models of :mod:`fault_injector.simulate`); ``NAME:pitot`` flies
        it with airspeed probes only and a 10 Hz GPS ground velocity (the wind model's case).
    real_logs : tuple of str
        Real logs whose first probe of each variable is triplex-emulated (real noise, no truth).
    seconds, imu_rate_hz, air_rate_hz : float
        Simulated flight length and rates.
    methods : tuple of str
        Names in :data:`METHODS`.
    workers : int
        Processes (1: in this process).
    cache_dir : str or None
        Where simulated flights are kept (None: not kept).
    config : EngineConfig
        Tuning of the two EKFs.
    """

    scenarios: tuple[str, ...] = tuple(SCENARIOS)
    seeds: tuple[int, ...] = tuple(range(1, 51))
    aircraft: tuple[str, ...] = ("B747", "c172p", "c172p:pitot")
    real_logs: tuple[str, ...] = ()
    seconds: float = 60.0
    imu_rate_hz: float = 50.0
    air_rate_hz: float = 25.0
    methods: tuple[str, ...] = METHODS
    workers: int = 2
    cache_dir: str | None = None
    config: EngineConfig = field(default_factory=EngineConfig)

    def __post_init__(self) -> None:
        unknown = [s for s in self.scenarios if s not in SCENARIOS]
        if unknown:
            raise ValueError(f"unknown scenario '{unknown[0]}' (known: {', '.join(SCENARIOS)})")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown method '{unknown[0]}' (known: {', '.join(METHODS)})")


def quick_campaign(**overrides) -> Campaign:
    """Table 1, Perpignan and the fault-free pitch manoeuvre on the B747, 2 seeds."""
    return replace(Campaign(scenarios=QUICK_SCENARIOS, seeds=(1, 2), aircraft=("B747",)), **overrides)


#: The fields of a :class:`Row` that add up when rows are pooled.
_COUNTED = (
    "flights",
    "flight_hours",
    "steps",
    "faults",
    "detected",
    "false_alarms",
    "flights_with_alarm",
    "correct",
    "variables",
)


@dataclass
class Row:
    """One method on one flight kind and scenario, over the seeds.

    ``sq_error``/``n_error`` pool the squared error against the truth (per variable, SI) of the
    fused value (the estimate at steps where every probe is out), at air-data steps from the
    method's isolation of a fault on that variable (its onset when missed; the first onset for the
    other variables; the whole flight when fault-free).
    """

    method: str
    flight: str
    scenario: str
    flights: int = 0
    flight_hours: float = 0.0
    faults: int = 0
    detected: int = 0
    delays: list[float] = field(default_factory=list)
    dtp: list[float] = field(default_factory=list)
    false_alarms: int = 0
    flights_with_alarm: int = 0
    correct: int = 0
    variables: int = 0
    steps: int = 0
    sq_error: dict[str, float] = field(default_factory=dict)
    n_error: dict[str, int] = field(default_factory=dict)

    def add_run(self, r: dict) -> None:
        """Count one scored run (what :func:`_score_run` returns)."""
        self.flights += 1
        self.flight_hours += r["hours"]
        self.steps += r["steps"]
        self.faults += len(r["faults"])
        for fault_type, detected, delay in r["faults"]:
            if detected:
                self.detected += 1
                self.delays.append(delay)
                self.dtp.append(delay / T_MAX_S[fault_type])
        self.false_alarms += r["false_alarms"]
        self.flights_with_alarm += r["false_alarms"] > 0
        self.correct += r["correct"]
        self.variables += r["variables"]
        self._add_errors(r["sq"], r["n"])

    def add(self, other: Row) -> None:
        """Pool another row into this one (for summaries over flights and scenarios)."""
        for name in _COUNTED:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.delays += other.delays
        self.dtp += other.dtp
        self._add_errors(other.sq_error, other.n_error)

    def _add_errors(self, sq: dict[str, float], n: dict[str, int]) -> None:
        for name, value in sq.items():
            self.sq_error[name] = self.sq_error.get(name, 0.0) + value
            self.n_error[name] = self.n_error.get(name, 0) + n[name]

    def rms(self, variable: str) -> float | None:
        n = self.n_error.get(variable, 0)
        return math.sqrt(self.sq_error[variable] / n) if n else None

    def summary(self) -> dict:
        """The row's figures (what ``--json`` prints)."""
        return {
            "method": self.method,
            "flight": self.flight,
            "scenario": self.scenario,
            "flights": self.flights,
            "flight_hours": self.flight_hours,
            "steps": self.steps,
            "faults": self.faults,
            "detected": self.detected,
            "missed_detection_rate": _ratio(self.faults - self.detected, self.faults),
            "delay_median_s": _percentile(self.delays, 50),
            "delay_p95_s": _percentile(self.delays, 95),
            "dtp_median": _percentile(self.dtp, 50),
            "dtp_p95": _percentile(self.dtp, 95),
            "false_alarms": self.false_alarms,
            "false_alarms_per_hour": _ratio(self.false_alarms, self.flight_hours),
            "flights_with_alarm": self.flights_with_alarm,
            "share_flights_with_alarm": _ratio(self.flights_with_alarm, self.flights),
            "correct": self.correct,
            "variables": self.variables,
            "correct_isolation_rate": _ratio(self.correct, self.variables),
            "rms_tas_m_s": self.rms("tas"),
            "rms_alpha_deg": _degrees(self.rms("alpha")),
            "rms_beta_deg": _degrees(self.rms("beta")),
        }


# ---------------------------------------------------------------------------------------------
# Flights


@dataclass(frozen=True)
class _Run:
    """Engine steps of one flight with one seed's faults, its manifest and the truth per step."""

    batch: StepBatch
    layout: ProbeLayout
    manifest: dict
    truth: np.ndarray  # shape (n, 3): tas, alpha, beta at batch.t (NaN where unknown)


def _draw_faults(scenario: Scenario, rng: np.random.Generator, onset: float, monitored: tuple[str, ...]):
    from fault_injector.faults import FAULT_TYPES

    faults = []
    for template in scenario.faults:
        variable = template.variable or str(rng.choice(monitored))
        if variable not in monitored:
            return None
        probes = [None] if template.probes == 0 else sorted(rng.choice(3, template.probes, replace=False) + 1)
        for p in probes:
            faults.append(
                FAULT_TYPES[template.type](
                    variable,
                    None if p is None else int(p),
                    onset,
                    None,
                    template.amplitude,
                    **dict(template.params),
                )
            )
    return faults


def _rng(kind: str, flight: str, scenario: str, seed: int) -> np.random.Generator:
    """The seed's draws (probes, variable, onset), the same whatever else the campaign holds."""
    return np.random.default_rng([seed, zlib.crc32(f"{kind}|{flight}|{scenario}".encode())])


PITOT_ONLY = ":pitot"
#: GPS ground-velocity noise of the pitot-only flights, m/s.
GPS_VELOCITY_SIGMA_M_S = 0.1


def flight_spec(campaign: Campaign, aircraft: str, scenario: Scenario):
    """The simulated flight a scenario runs on (``NAME:pitot`` flies ``NAME``)."""
    from fault_injector.simulate import FlightSpec

    return FlightSpec(
        aircraft=aircraft.removesuffix(PITOT_ONLY),
        seconds=campaign.seconds,
        manoeuvre=scenario.manoeuvre,
        rate_hz=campaign.imu_rate_hz,
        wind_north_m_s=scenario.wind_m_s[0],
        wind_east_m_s=scenario.wind_m_s[1],
        turbulence=scenario.turbulence,
        settle_s=scenario.settle_s,
    )


@lru_cache(maxsize=32)
def _simulated(spec, cache_dir: str | None):
    from fault_injector.simulate import simulate_cached

    return simulate_cached(spec, cache_dir)


def simulated_run(campaign: Campaign, aircraft: str, scenario_name: str, seed: int) -> _Run | None:
    """One simulated flight of ``scenario_name`` with ``seed``'s noise and faults.

    None when a pitot-only flight (``NAME:pitot``) is asked for a fault on alpha or beta.
    """
    from fault_injector.flightlog import BOOT_OFFSET_S, SensorSuite, manifest, simulated_flight_streams
    from fault_injector.triplex import TriplexConfig

    from .core.assemble import held_velocity

    scenario = SCENARIOS[scenario_name]
    pitot_only = aircraft.endswith(PITOT_ONLY)
    monitored = ("tas",) if pitot_only else MONITORED
    flight = _simulated(flight_spec(campaign, aircraft, scenario), campaign.cache_dir)
    rng = _rng("sim", aircraft, scenario_name, seed)
    onset = BOOT_OFFSET_S + float(rng.uniform(*scenario.onset_s))
    faults = _draw_faults(scenario, rng, onset, monitored)
    if faults is None:
        return None
    streams, truth = simulated_flight_streams(
        flight, faults, seed, SensorSuite(air_rate_hz=campaign.air_rate_hz), TriplexConfig()
    )
    t = streams.t_imu
    columns, fresh_cols = [], []
    for name in monitored:
        t_air, values, present = streams.probes[name]
        idx = np.searchsorted(t, t_air - 1e-9)
        for p in range(values.shape[0]):
            col, fresh = np.full(len(t), np.nan), np.zeros(len(t), dtype=bool)
            col[idx], fresh[idx] = values[p], present[p]
            columns.append(col)
            fresh_cols.append(fresh)
    velocity = None
    if pitot_only:
        noise = np.random.default_rng([seed, 2]).normal(
            0.0, GPS_VELOCITY_SIGMA_M_S, streams.ground_velocity.shape
        )
        velocity = held_velocity(streams.t_slow, streams.ground_velocity + noise, t, 1.0)
    batch = StepBatch(
        t,
        streams.imu,
        streams.attitude[:, :2],
        np.ones(len(t), bool),
        np.stack(columns, 1),
        np.stack(fresh_cols, 1),
        np.full(len(t), flight.gravity),
        velocity,
    )
    layout = ProbeLayout((3, 0, 0) if pitot_only else (3, 3, 3))
    return _Run(batch, layout, manifest(seed, faults), truth[:, 1:4])


@lru_cache(maxsize=8)
def _real_assembly(path: str, config: EngineConfig):
    """A real log's steps and its truth: the first probe of each variable where fresh, shape (n, 3)."""
    from .core.assemble import assemble
    from .sources import read_log

    assembly = assemble(read_log(path), config)
    batch, layout = assembly.batch, assembly.layout
    truth = np.full((len(batch), 3), np.nan)
    for v, name in enumerate(MONITORED):
        if layout.counts[v]:
            col = layout.column(name, 1)
            fresh = batch.probes_fresh[:, col]
            truth[fresh, v] = batch.probes[fresh, col]
    return assembly, truth


def real_run(campaign: Campaign, path: str, scenario_name: str, seed: int) -> _Run | None:
    """A real log, its first probe of each variable triplex-emulated with ``seed``'s faults.

    None when the scenario needs a variable the log does not measure. The truth is the logged
    channel the probes were emulated from (real noise included), where it was fresh.
    """
    from fault_injector.flightlog import manifest
    from fault_injector.inject import BatchInjector
    from fault_injector.triplex import TriplexConfig

    scenario = SCENARIOS[scenario_name]
    assembly, truth = _real_assembly(path, campaign.config)
    batch, layout = assembly.batch, assembly.layout
    monitored = tuple(v for v, c in zip(MONITORED, layout.counts) if c)
    rng = _rng("real", Path(path).name, scenario_name, seed)
    t0, t1 = float(batch.t[0]), float(batch.t[-1])
    onset = t0 + (t1 - t0) * float(rng.uniform(*scenario.onset_s)) / 60.0
    faults = _draw_faults(scenario, rng, onset, monitored)
    if faults is None or (scenario.fault_free and scenario.name != "none"):
        return None  # a real flight is what it was: no manoeuvre, wind or turbulence to choose
    injector = BatchInjector(layout, faults, seed, TriplexConfig())
    return _Run(injector(batch), injector.layout, manifest(seed, faults), truth)


# ---------------------------------------------------------------------------------------------
# Running and scoring


def _score_run(method: str, run: _Run, config: EngineConfig) -> dict:
    out = _engine(method, run, config).run(run.batch)
    t = run.batch.t
    s = score(run.manifest, [e.as_dict() for e in out.events], float(t[-1]), _probe_counts(run.layout))
    onsets = [f["t_start"] for f in run.manifest["faults"]]
    first_onset = min(onsets) if onsets else -math.inf
    sq, n = {}, {}
    var_of_column = run.layout.variable_index
    fresh_any = [run.batch.probes_fresh[:, var_of_column == v].any(axis=1) for v in range(3)]
    for v, name in enumerate(MONITORED):
        if not run.layout.counts[v]:
            continue
        on_v = [f for f in s["faults"] if f["variable"] == name]
        if on_v:
            hits = [f["t_start"] + f["delay_s"] for f in on_v if f["detected"]]
            t_from = min(hits) if hits else min(f["t_start"] for f in on_v)
        else:
            t_from = first_onset
        # What the crew is given: the fused value, or the estimate while every probe is out.
        given = np.where(np.isfinite(out.fused[:, v]), out.fused[:, v], out.state[:, v])
        err = given - run.truth[:, v]
        keep = (t >= t_from) & np.isfinite(err) & fresh_any[v]
        sq[name], n[name] = float(np.sum(err[keep] ** 2)), int(keep.sum())
    return {
        "steps": len(t),
        "hours": float(t[-1] - t[0]) / 3600.0,
        "faults": [(f["type"], f["detected"], f["delay_s"]) for f in s["faults"]],
        "false_alarms": len(s["false_alarms"]),
        "correct": sum(s["correct_isolation"].values()),
        "variables": len(s["correct_isolation"]),
        "sq": sq,
        "n": n,
    }


def _engine(method: str, run: _Run, config: EngineConfig):
    """The method on the run's model: a pitot-only real log with GPS gets the wind model."""
    if method == MedianVoter.name:
        return MedianVoter(run.layout)
    return engine_for(run.layout, run.batch.velocity is not None, config, plain=method == PlainEkf.name)


def _probe_counts(layout: ProbeLayout) -> dict[str, int]:
    return {name: c for name, c in zip(MONITORED, layout.counts) if c}


@dataclass(frozen=True)
class _Task:
    kind: str  # "sim" or "real"
    flight: str  # aircraft name or log path
    scenario: str
    seeds: tuple[int, ...]


def _run_task(campaign: Campaign, task: _Task) -> list[tuple[str, str, str, dict]]:
    results = []
    label = task.flight if task.kind == "sim" else f"real:{Path(task.flight).name}"
    for seed in task.seeds:
        if task.kind == "sim":
            run = simulated_run(campaign, task.flight, task.scenario, seed)
        else:
            run = real_run(campaign, task.flight, task.scenario, seed)
        if run is None:
            return results
        for method in campaign.methods:
            results.append((method, label, task.scenario, _score_run(method, run, campaign.config)))
    return results


def _tasks(campaign: Campaign) -> list[_Task]:
    tasks = []
    for aircraft in campaign.aircraft:
        for scenario in campaign.scenarios:
            tasks.append(_Task("sim", aircraft, scenario, campaign.seeds))
    for path in campaign.real_logs:
        for scenario in campaign.scenarios:
            tasks.append(_Task("real", str(path), scenario, campaign.seeds))
    return tasks


def prepare_flights(campaign: Campaign) -> int:
    """Fly (or find in the cache) every simulated flight the campaign needs; returns how many."""
    specs = {flight_spec(campaign, a, SCENARIOS[s]) for a in campaign.aircraft for s in campaign.scenarios}
    if campaign.workers > 1 and campaign.cache_dir is not None and len(specs) > 1:
        with concurrent.futures.ProcessPoolExecutor(campaign.workers) as pool:
            list(pool.map(_simulated, specs, [campaign.cache_dir] * len(specs)))
    else:
        for spec in specs:
            _simulated(spec, campaign.cache_dir)
    return len(specs)


def run_campaign(campaign: Campaign, progress: Callable[[int, int], None] | None = None) -> list[Row]:
    """Every method on every flight, scenario and seed; one :class:`Row` per (method, flight, scenario).

    Raises
    ------
    adsmon.sources.SourceError, adsmon.core.assemble.NotMonitorableError
        A real log cannot be read or monitored (one line).
    """
    prepare_flights(campaign)
    tasks = _tasks(campaign)
    rows: dict[tuple[str, str, str], Row] = {}
    done = 0

    def collect(results) -> None:
        nonlocal done
        for method, flight, scenario, r in results:
            rows.setdefault((method, flight, scenario), Row(method, flight, scenario)).add_run(r)
        done += 1
        if progress is not None:
            progress(done, len(tasks))

    if campaign.workers > 1 and len(tasks) > 1:
        with concurrent.futures.ProcessPoolExecutor(campaign.workers) as pool:
            for results in pool.map(_run_task, [campaign] * len(tasks), tasks):
                collect(results)
    else:
        for task in tasks:
            collect(_run_task(campaign, task))
    method_order = {m: i for i, m in enumerate(campaign.methods)}
    scenario_order = {name: i for i, name in enumerate(SCENARIOS)}
    return sorted(
        rows.values(),
        key=lambda r: (
            method_order[r.method],
            r.flight.startswith("real:"),
            r.flight,
            scenario_order[r.scenario],
        ),
    )


# ---------------------------------------------------------------------------------------------
# Tables


def _ratio(a: float, b: float) -> float | None:
    return a / b if b else None


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _degrees(radians: float | None) -> float | None:
    return None if radians is None else math.degrees(radians)


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def markdown_table(rows: list[Row]) -> str:
    """The campaign as a markdown table, one line per (method, flight, scenario)."""
    lines = [
        "| method | flight | scenario | flights | detected | MDR | delay s median / p95 | DTP median / p95 "
        "| FAR /h | flights with alarm | correct isolation | RMS tas m/s | RMS alpha deg | RMS beta deg |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s = r.summary()
        lines.append(
            f"| {r.method} | {r.flight} | {r.scenario} | {r.flights} | {r.detected}/{r.faults} "
            f"| {_fmt(s['missed_detection_rate'], '.0%')} "
            f"| {_fmt(s['delay_median_s'], '.2f')} / {_fmt(s['delay_p95_s'], '.2f')} "
            f"| {_fmt(s['dtp_median'], '.2f')} / {_fmt(s['dtp_p95'], '.2f')} "
            f"| {_fmt(s['false_alarms_per_hour'], '.0f')} | {r.flights_with_alarm}/{r.flights} "
            f"| {_fmt(s['correct_isolation_rate'], '.0%')} | {_fmt(s['rms_tas_m_s'], '.2f')} "
            f"| {_fmt(s['rms_alpha_deg'], '.2f')} | {_fmt(s['rms_beta_deg'], '.2f')} |"
        )
    return "\n".join(lines)


def summary_table(rows: list[Row]) -> str:
    """Per method, over the simulated flights and per real log (and pitot-only aircraft): faults
    detected, correct isolation, false alarms on fault-free flights."""
    pooled: dict[tuple[str, str], tuple[Row, Row]] = {}
    for r in rows:
        kind = r.flight if r.flight.startswith("real:") or r.flight.endswith(PITOT_ONLY) else "simulated"
        every, fault_free = pooled.setdefault(
            (r.method, kind), (Row(r.method, kind, ""), Row(r.method, kind, ""))
        )
        every.add(r)
        if SCENARIOS[r.scenario].fault_free:
            fault_free.add(r)
    lines = [
        "| method | flights | faults detected | median delay s | correct isolation "
        "| fault-free flights with alarm | FAR /h (fault-free) |",
        "|---|---|---|---|---|---|---|",
    ]
    for (method, kind), (every, fault_free) in pooled.items():
        s, ff = every.summary(), fault_free.summary()
        lines.append(
            f"| {method} | {kind} | {every.detected}/{every.faults} | {_fmt(s['delay_median_s'], '.2f')} "
            f"| {_fmt(s['correct_isolation_rate'], '.0%')} "
            f"| {fault_free.flights_with_alarm}/{fault_free.flights} "
            f"| {_fmt(ff['false_alarms_per_hour'], '.0f')} |"
        )
    return "\n".join(lines)
