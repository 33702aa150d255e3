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
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from .core.autopilot_baselines import ArduPilotAirspeedHealth, Px4AirspeedValidator
from .core.baselines import MedianVoter, VoterConfig
from .core.config import MONITORED, EngineConfig
from .core.engine import FdiEngine, PlainEkf
from .core.models import engine_for
from .core.score import score
from .core.types import ProbeLayout, StepBatch, StepOutputs

#: The voter with thresholds tuned to the campaign: per flight kind and variable, the lowest that
#: raises no alarm on the campaign's fault-free flights (see :func:`tuned_voter_thresholds`).
TUNED_VOTER = "median-voter-tuned"
#: What drone autopilots run today (PX4's airspeed validation, ArduPilot's airspeed health): they
#: judge airspeed probes only, so their rows hold the runs with an airspeed fault or none.
AUTOPILOT_METHODS = (Px4AirspeedValidator.name, ArduPilotAirspeedHealth.name)
#: The adaptive EKF scored as the autopilot baselines are: on airspeed only (its runs, faults and
#: isolations on airspeed), to compare like with like. Not in the default campaign (``--method``).
AIRSPEED_EKF = f"{FdiEngine.name}-airspeed"
#: Methods scored on airspeed alone.
AIRSPEED_ONLY = (*AUTOPILOT_METHODS, AIRSPEED_EKF)
#: The methods compared by default (each runs on the flight's model, see :func:`_engine`).
METHODS = (FdiEngine.name, PlainEkf.name, MedianVoter.name, TUNED_VOTER, *AUTOPILOT_METHODS)
#: Every method a campaign can run.
KNOWN_METHODS = (*METHODS, AIRSPEED_EKF)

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


#: ``map_tasks(function, *iterables)``: one task per item, the results in order (``map``'s contract).
MapTasks = Callable[..., Iterator]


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
    amplitude_max : float or None
        Given: the amplitude is drawn per seed uniformly in ``[amplitude, amplitude_max]`` (the
        same for every probe of the fault).
    """

    type: str
    variable: str | None = None
    probes: int = 1
    amplitude: float = 0.0
    params: tuple[tuple[str, float], ...] = ()
    amplitude_max: float | None = None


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
    world : tuple of str
        Where the world differs from the engine's model (names in :data:`WORLD_MISMATCHES`), drawn
        per seed by :func:`world_draw`; empty: the simulator's own world (the paper's).
    probe_noise_x : tuple of float
        With ``probe-noise``: each probe's noise is drawn log-uniformly in this range, times the
        configured sigma.
    gust_m_s : float
        A gust front of this size (m/s, horizontal, direction drawn per seed), rising over 1 s at
        ``gust_at_s`` (0: none).
    """

    name: str
    faults: tuple[FaultTemplate, ...] = ()
    manoeuvre: str = "cruise"
    turbulence: str = "none"
    wind_m_s: tuple[float, float] = (0.0, 0.0)
    settle_s: float = 0.0
    onset_s: tuple[float, float] = (15.0, 35.0)
    world: tuple[str, ...] = ()
    probe_noise_x: tuple[float, float] = (0.3, 5.0)
    gust_m_s: float = 0.0
    gust_at_s: float = 30.0

    @property
    def fault_free(self) -> bool:
        return not self.faults


def _pair(type_: str, variable: str, amplitude: float = 0.0, **params: float) -> FaultTemplate:
    return FaultTemplate(type_, variable, 2, amplitude, tuple(params.items()))


def _one(type_: str, amplitude: float = 0.0, **params: float) -> FaultTemplate:
    return FaultTemplate(type_, None, 1, amplitude, tuple(params.items()))


#: Ways the world of a simulated flight can differ from the engine's model (see :func:`world_draw`).
WORLD_MISMATCHES = (
    "earth",  # JSBSim's rotating WGS-84 Earth (Coriolis, transport rate), not the flat still planet
    "trajectory",  # one of VARIANTS_PER_AIRCRAFT flights: manoeuvre kind and size, speed, altitude
    "wind",  # a settled wind of 0-15 m/s from any direction
    "probe-noise",  # each probe its own noise, 0.3x-5x the configured sigma
    "probe-scale",  # probe scale-factor errors up to 0.05 % (more reads as a bias fault)
    # accel 0.05-0.3 m/s^2 and gyro 0.05-0.3 deg/s per axis, random signs, random walk; and the
    # heading the gyros leave, 1-5 deg off (what the pitot-only model starts its wind from)
    "imu-bias",
    "imu-noise",  # IMU white noise 3x-30x the defaults
    "vibration",  # narrow-band accelerometer noise, 0.05-0.5 m/s^2 RMS at 8-20 Hz
    "imu-scale",  # IMU scale-factor errors 0.5-2 %
    "gps-lag",  # a 0.2-0.5 s lag of the GPS ground velocity (what the pitot-only model uses)
    "ground",  # the flight starts on the ground: a take-off roll (c172p), where the model has no wheels
)
#: Every mismatch at once.
WORLD = WORLD_MISMATCHES
#: Distinct trajectories per aircraft (a seed flies variant (seed - 1) % this): bounded, so that the
#: flight cache stays small and an empty-cache campaign fast.
VARIANTS_PER_AIRCRAFT = 12
#: A scenario manoeuvre that the trajectory variant chooses.
VARIED = "varied"

_TABLE1 = (
    ("table1-1", (_pair("oscillation", "alpha", 0.03, frequency_hz=0.5),)),
    ("table1-2", (_pair("runaway", "beta", 0.33, ramp_s=1.0),)),
    ("table1-3", (_pair("noise", "tas", 0.03),)),
    (
        "table1-4",
        (
            _pair("oscillation", "alpha", 0.04, frequency_hz=0.5),
            _pair("oscillation", "tas", 0.04, frequency_hz=0.5),
        ),
    ),
)
_PERPIGNAN = (_pair("stuck", "alpha"),)
_TRIPLE_PITOT = (FaultTemplate("runaway", "tas", 0, -0.10, (("ramp_s", 30.0),)),)
#: Two pitots drifting together at 0.05-0.3 m/s per second (issue 11): amplitude per second of drift.
_DRIFT_PAIR_SLOW = (FaultTemplate("drift", "tas", 2, 0.05 / 300.0, (("over_s", 1.0),), 0.3 / 300.0),)


def _world_rows() -> tuple[Scenario, ...]:
    """The world-mismatch rows (issue 10) and the turbulence, gust and steady rows (issue 11)."""
    rows = [
        # One mismatch at a time, fault-free: which one the engine cannot take.
        Scenario("world-earth", world=("earth",)),
        Scenario("world-trajectory", manoeuvre=VARIED, world=("trajectory", "wind")),
        Scenario("world-noise-low", world=("probe-noise",), probe_noise_x=(0.3, 1.0)),
        Scenario("world-noise-high", world=("probe-noise",), probe_noise_x=(1.0, 5.0)),
        Scenario("world-probe-scale", world=("probe-scale",)),
        Scenario("world-imu-bias", world=("imu-bias",)),
        Scenario("world-imu-noise", world=("imu-noise", "vibration")),
        Scenario("world-imu-scale", world=("imu-scale",)),
        Scenario("world-gps-lag", world=("gps-lag",)),
        # Everything at once, fault-free and with the faults of the acceptance.
        Scenario("world-none", manoeuvre=VARIED, world=WORLD),
    ]
    rows += [Scenario(f"world-{name}", faults, manoeuvre=VARIED, world=WORLD) for name, faults in _TABLE1]
    rows += [
        Scenario("world-perpignan", _PERPIGNAN, manoeuvre="pitch", onset_s=(3.0, 8.0), world=WORLD),
        Scenario("world-bias-3pct", (_one("bias", 0.03),), manoeuvre=VARIED, world=WORLD),
        Scenario("world-drift", (_one("drift", 0.03, over_s=20.0),), manoeuvre=VARIED, world=WORLD),
        Scenario("world-triple-pitot", _TRIPLE_PITOT, manoeuvre=VARIED, world=WORLD),
        # Issue 11: the stuck pair in steady flight, two pitots drifting slowly, a gust front.
        Scenario("world-perpignan-steady", _PERPIGNAN, world=WORLD),
        Scenario("world-drift-pair-slow", _DRIFT_PAIR_SLOW, manoeuvre=VARIED, world=WORLD),
        Scenario("world-gust-front", manoeuvre=VARIED, world=WORLD, gust_m_s=5.0),
        Scenario(
            "world-gust-front-bias-3pct",
            (_one("bias", 0.03),),
            manoeuvre=VARIED,
            world=WORLD,
            gust_m_s=5.0,
            onset_s=(35.0, 45.0),
        ),
    ]
    for level in ("light", "moderate"):
        turb = dict(manoeuvre=VARIED, turbulence=level, world=WORLD)
        rows.append(Scenario(f"world-turb-{level}-none", **turb))
        rows += [Scenario(f"world-turb-{level}-{name}", faults, **turb) for name, faults in _TABLE1]
        rows += [
            Scenario(
                f"world-turb-{level}-perpignan",
                _PERPIGNAN,
                manoeuvre="pitch",
                turbulence=level,
                onset_s=(3.0, 8.0),
                world=WORLD,
            ),
            Scenario(f"world-turb-{level}-bias-3pct", (_one("bias", 0.03),), **turb),
            Scenario(f"world-turb-{level}-triple-pitot", _TRIPLE_PITOT, **turb),
        ]
    # Severe turbulence in cruise only: a climbing c172p stalls out of the envelope in it.
    rows.append(Scenario("world-turb-severe-none", turbulence="severe", world=WORLD))
    # A take-off roll from a runway (c172p only): standing, the roll, rotation and the climb; alone,
    # then fault-free and with a bias once airborne in the mismatched world.
    rows += [
        Scenario("world-takeoff-calm", manoeuvre="takeoff", world=("ground",)),
        Scenario("world-takeoff", manoeuvre="takeoff", world=WORLD),
        Scenario(
            "world-takeoff-bias-3pct", (_one("bias", 0.03),), "takeoff", world=WORLD, onset_s=(35.0, 45.0)
        ),
    ]
    return tuple(rows)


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
        *_world_rows(),
    )
}

QUICK_SCENARIOS = ("table1-1", "table1-2", "table1-3", "table1-4", "perpignan", "clean-pitch")
#: The default campaign: the simulator's own world (the world rows are ``--world``).
DEFAULT_SCENARIOS = tuple(name for name, s in SCENARIOS.items() if not s.world)
#: ``adsmon evaluate --world``: the world-mismatch, turbulence, gust and steady-flight rows.
WORLD_SCENARIOS = tuple(name for name, s in SCENARIOS.items() if s.world)
#: ``adsmon evaluate --world --quick``.
WORLD_QUICK_SCENARIOS = (
    "world-none",
    "world-noise-high",
    "world-imu-bias",
    "world-table1-2",
    "world-perpignan",
    "world-bias-3pct",
)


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
        Tuning of the two EKFs (the default in every campaign row: never what the simulator drew).
    tlog_every : int
        Every simulated run whose seed is a multiple of this goes through the production path (a
        .tlog written, read back with ``read_log`` and ``assemble``); 0: none.
    """

    scenarios: tuple[str, ...] = DEFAULT_SCENARIOS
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
    tlog_every: int = 0

    def __post_init__(self) -> None:
        unknown = [s for s in self.scenarios if s not in SCENARIOS]
        if unknown:
            raise ValueError(f"unknown scenario '{unknown[0]}' (known: {', '.join(SCENARIOS)})")
        unknown = [m for m in self.methods if m not in KNOWN_METHODS]
        if unknown:
            raise ValueError(f"unknown method '{unknown[0]}' (known: {', '.join(KNOWN_METHODS)})")
        if self.tlog_every < 0:
            raise ValueError(f"tlog_every must be >= 0, got {self.tlog_every}")


def quick_campaign(**overrides) -> Campaign:
    """Table 1, Perpignan and the fault-free pitch manoeuvre on the B747, 2 seeds."""
    return replace(Campaign(scenarios=QUICK_SCENARIOS, seeds=(1, 2), aircraft=("B747",)), **overrides)


def world_campaign(quick: bool = False, **overrides) -> Campaign:
    """The world rows (:data:`WORLD_SCENARIOS`), seeds 25 and 50 through the production path (a
    .tlog costs seconds to write and read).

    ``quick``: :data:`WORLD_QUICK_SCENARIOS` on the B747 and the c172p, 2 seeds.
    """
    base = Campaign(scenarios=WORLD_SCENARIOS, tlog_every=25)
    if quick:
        base = replace(
            base, scenarios=WORLD_QUICK_SCENARIOS, seeds=(1, 2), aircraft=("B747", "c172p"), tlog_every=2
        )
    return replace(base, **overrides)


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
    "mismatch_hours",
    "via_tlog",
)


@dataclass
class Row:
    """One method on one flight kind and scenario, over the seeds.

    ``sq_error``/``n_error`` pool the squared error against the truth (per variable, SI) of the
    fused value (the estimate at steps where every probe is out), at air-data steps from the
    variable's first fault on, the same stretch for every method (the first onset for the other
    variables; the whole flight when fault-free). ``mismatch_hours`` pools the flight time
    with a variable in ``model_mismatch`` (not a false alarm), ``via_tlog`` the runs that went
    through the production path, ``voter`` the tuned voter's thresholds (SI).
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
    mismatch_hours: float = 0.0
    via_tlog: int = 0
    voter: dict | None = None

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
        self.mismatch_hours += r["mismatch_hours"]
        self.via_tlog += r["via_tlog"]
        if r.get("voter") is not None:
            self.voter = r["voter"]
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
            "model_mismatch_share": _ratio(self.mismatch_hours, self.flight_hours),
            "via_tlog": self.via_tlog,
            "voter_thresholds": self.voter,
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
    #: The GPS ground velocity at batch.t for the autopilot baselines where the batch has none (a
    #: flight with vanes: the EKFs do not use it, an autopilot always has it).
    gps: np.ndarray | None = None


def _draw_faults(scenario: Scenario, rng: np.random.Generator, onset: float, monitored: tuple[str, ...]):
    from fault_injector.faults import FAULT_TYPES

    faults = []
    for template in scenario.faults:
        variable = template.variable or str(rng.choice(monitored))
        if variable not in monitored:
            return None
        probes = [None] if template.probes == 0 else sorted(rng.choice(3, template.probes, replace=False) + 1)
        amplitude = template.amplitude
        if template.amplitude_max is not None:
            amplitude = float(rng.uniform(template.amplitude, template.amplitude_max))
        for p in probes:
            faults.append(
                FAULT_TYPES[template.type](
                    variable,
                    None if p is None else int(p),
                    onset,
                    None,
                    amplitude,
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


#: Trajectory variants: altitude (m) and TAS factor ranges per aircraft.
_VARIANT_ENVELOPE = {"B747": ((6000.0, 11000.0), (0.9, 1.05)), "c172p": ((500.0, 2500.0), (0.9, 1.1))}


def trajectory_variant(aircraft: str, variant: int) -> dict:
    """FlightSpec fields of trajectory ``variant`` (0 .. VARIANTS_PER_AIRCRAFT - 1) of ``aircraft``.

    Drawn from (aircraft, variant) alone, so that a variant is the same flight in every scenario
    and campaign (and flown once into the cache): the manoeuvre kind cycles through the five, its
    size 0.5x-1.5x, speed, altitude, heading, latitude and the manoeuvre time are drawn.
    """
    from fault_injector.simulate import AIRBORNE_MANOEUVRES, AIRCRAFT

    rng = np.random.default_rng([variant, zlib.crc32(f"variant|{aircraft}".encode())])
    (alt_lo, alt_hi), (tas_lo, tas_hi) = _VARIANT_ENVELOPE.get(aircraft, ((1000.0, 3000.0), (0.95, 1.05)))
    return {
        "manoeuvre": AIRBORNE_MANOEUVRES[variant % len(AIRBORNE_MANOEUVRES)],
        "amplitude": round(float(rng.uniform(0.5, 1.5)), 3),
        "altitude_m": round(float(rng.uniform(alt_lo, alt_hi)), 1),
        "tas_m_s": round(AIRCRAFT[aircraft][1] * float(rng.uniform(tas_lo, tas_hi)), 2),
        "heading_deg": round(float(rng.uniform(0.0, 360.0)), 1),
        "latitude_deg": round(float(rng.uniform(-60.0, 60.0)), 2),
        "manoeuvre_at_s": round(float(rng.uniform(8.0, 20.0)), 2),
    }


def flyable(aircraft: str, scenario: Scenario) -> bool:
    """Whether JSBSim can fly the scenario's flight on this aircraft (a take-off needs a runway model)."""
    from fault_injector.simulate import TAKEOFF

    return scenario.manoeuvre != "takeoff" or aircraft.removesuffix(PITOT_ONLY) in TAKEOFF


def flight_spec(campaign: Campaign, aircraft: str, scenario: Scenario, seed: int = 1):
    """The simulated flight a scenario runs on (``NAME:pitot`` flies ``NAME``).

    World rows fly one of :data:`VARIANTS_PER_AIRCRAFT` trajectories (chosen by the seed), with a
    settled wind drawn per variant, a distinct turbulence realisation per seed, and a gust front
    where the scenario has one; the other rows do not depend on the seed.
    """
    from fault_injector.simulate import FlightSpec

    base = aircraft.removesuffix(PITOT_ONLY)
    fields: dict = dict(
        aircraft=base,
        seconds=campaign.seconds,
        manoeuvre=scenario.manoeuvre,
        rate_hz=campaign.imu_rate_hz,
        wind_north_m_s=scenario.wind_m_s[0],
        wind_east_m_s=scenario.wind_m_s[1],
        turbulence=scenario.turbulence,
        settle_s=scenario.settle_s,
    )
    if scenario.world:
        variant = (seed - 1) % VARIANTS_PER_AIRCRAFT
        drawn = trajectory_variant(base, variant)
        if scenario.manoeuvre == "takeoff":
            # From a sea-level runway, the roll starting 3 s in: no cruise speed or altitude to draw.
            drawn = {k: drawn[k] for k in ("heading_deg", "latitude_deg")}
            fields["manoeuvre_at_s"] = 3.0
        if "trajectory" in scenario.world:
            fields.update(drawn)
        if scenario.manoeuvre != VARIED:
            fields["manoeuvre"] = scenario.manoeuvre
        elif "trajectory" not in scenario.world:
            fields["manoeuvre"] = "cruise"
        if "earth" in scenario.world:
            fields["earth"] = "wgs84"
        rng = np.random.default_rng([variant, zlib.crc32(f"wind|{base}".encode())])
        speed, direction = float(rng.uniform(0.0, 15.0)), float(rng.uniform(0.0, 2 * math.pi))
        if "wind" in scenario.world:
            fields.update(
                wind_north_m_s=round(speed * math.cos(direction), 2),
                wind_east_m_s=round(speed * math.sin(direction), 2),
                settle_s=30.0,
            )
        if scenario.turbulence != "none":
            fields["turbulence_seed"] = seed
        if scenario.gust_m_s:
            towards = float(rng.uniform(0.0, 2 * math.pi))
            fields.update(
                gust_at_s=scenario.gust_at_s,
                gust_north_m_s=round(scenario.gust_m_s * math.cos(towards), 3),
                gust_east_m_s=round(scenario.gust_m_s * math.sin(towards), 3),
                gust_rise_s=1.0,
            )
    return FlightSpec(**fields)


def _signs(rng: np.random.Generator, k: int) -> np.ndarray:
    """``k`` random signs (+-1)."""
    return np.where(rng.random(k) < 0.5, -1.0, 1.0)


def world_draw(aircraft: str, scenario: Scenario, seed: int, pitot_only: bool = False):
    """The sensors of a world row, drawn per seed: never handed to the engine.

    Drawn from (aircraft, seed) alone, so that a seed's sensors are the same in every world row
    (a fault row and its fault-free row differ by the fault only); the scenario's ``world`` says
    which of the draws are used.

    Returns
    -------
    sensors : fault_injector.flightlog.SensorSuite
    triplex : fault_injector.triplex.TriplexConfig
    drawn : dict
        What was drawn (SI), for the run's manifest.
    """
    from fault_injector.flightlog import SensorSuite
    from fault_injector.triplex import TriplexConfig

    rng = _rng("world", aircraft.removesuffix(PITOT_ONLY), "", seed)
    on = set(scenario.world)
    accel_bias = rng.uniform(0.05, 0.3, 3) * _signs(rng, 3)
    gyro_bias = np.radians(rng.uniform(0.05, 0.3, 3)) * _signs(rng, 3)
    accel_walk, gyro_walk = float(rng.uniform(0.001, 0.005)), math.radians(float(rng.uniform(0.001, 0.005)))
    imu_noise_x = np.exp(rng.uniform(math.log(3.0), math.log(30.0), 2))
    vibration = rng.uniform(0.05, 0.5, 3)
    vibration_hz = float(rng.uniform(8.0, 20.0))
    imu_scale = rng.uniform(0.005, 0.02, 6) * _signs(rng, 6)
    gps_lag = float(rng.uniform(0.2, 0.5))
    lo, hi = scenario.probe_noise_x
    noise_x = np.exp(rng.uniform(math.log(lo), math.log(hi), (3, 3)))
    probe_scale = rng.uniform(-0.0005, 0.0005, (3, 3))
    heading_bias = math.radians(float(rng.uniform(1.0, 5.0))) * float(_signs(rng, 1)[0])
    base = SensorSuite()
    triplex = TriplexConfig()
    sensors = {"gps_velocity_sigma_m_s": GPS_VELOCITY_SIGMA_M_S if pitot_only else 0.0}
    if "imu-bias" in on:
        sensors.update(
            accel_bias_m_s2=tuple(accel_bias),
            gyro_bias_rad_s=tuple(gyro_bias),
            accel_bias_walk=accel_walk,
            gyro_bias_walk=gyro_walk,
            heading_bias_rad=heading_bias,
            heading_sigma_rad=base.attitude_sigma_rad,
        )
    if "imu-noise" in on:
        sensors.update(
            accel_sigma_m_s2=base.accel_sigma_m_s2 * float(imu_noise_x[0]),
            gyro_sigma_rad_s=base.gyro_sigma_rad_s * float(imu_noise_x[1]),
        )
    if "vibration" in on:
        sensors.update(vibration_m_s2=tuple(vibration), vibration_hz=vibration_hz)
    if "imu-scale" in on:
        sensors.update(accel_scale_error=tuple(imu_scale[:3]), gyro_scale_error=tuple(imu_scale[3:]))
    if "gps-lag" in on and pitot_only:
        sensors["gps_velocity_lag_s"] = gps_lag
    probe = {}
    if "probe-noise" in on:
        probe["probe_sigma"] = {
            name: tuple(triplex.sigma[name] * noise_x[v]) for v, name in enumerate(MONITORED)
        }
    if "probe-scale" in on:
        probe["scale_error"] = {name: tuple(probe_scale[v]) for v, name in enumerate(MONITORED)}
    suite = SensorSuite(**sensors)
    drawn = {
        k: (list(v) if isinstance(v, tuple) else v)
        for k, v in sensors.items()
        if getattr(suite, k) != getattr(base, k)
    }
    drawn.update({k: {n: list(t) for n, t in v.items()} for k, v in probe.items()})
    return suite, replace(triplex, **probe), drawn


@lru_cache(maxsize=32)
def _simulated(spec, cache_dir: str | None):
    from fault_injector.simulate import simulate_cached

    return simulate_cached(spec, cache_dir)


def simulated_streams(campaign: Campaign, aircraft: str, scenario_name: str, seed: int):
    """The sensor streams of one simulated run, before they become engine steps.

    Returns
    -------
    streams : fault_injector.flightlog.TriplexFlight or None
        None when a pitot-only flight (``NAME:pitot``) is asked for a fault on alpha or beta, or
        the aircraft cannot fly the scenario (a take-off). A pitot-only flight's streams carry
        the airspeed probes only.
    truth : ndarray, shape (n, 6)
        Boot time and the true ``[V_TAS, alpha, beta, phi, theta]`` at every IMU sample.
    manifest : dict
        The truth manifest (with the world's draws under ``world``).
    gravity : float
        The flight's gravity, m/s^2.
    """
    from fault_injector.flightlog import BOOT_OFFSET_S, SensorSuite, manifest, simulated_flight_streams
    from fault_injector.triplex import TriplexConfig

    scenario = SCENARIOS[scenario_name]
    pitot_only = aircraft.endswith(PITOT_ONLY)
    monitored = ("tas",) if pitot_only else MONITORED
    if not flyable(aircraft, scenario):
        return None, None, None, None
    flight = _simulated(flight_spec(campaign, aircraft, scenario, seed), campaign.cache_dir)
    rng = _rng("sim", aircraft, scenario_name, seed)
    onset = BOOT_OFFSET_S + float(rng.uniform(*scenario.onset_s))
    faults = _draw_faults(scenario, rng, onset, monitored)
    if faults is None:
        return None, None, None, None
    extra = {}
    if scenario.world:
        sensors, triplex, drawn = world_draw(aircraft, scenario, seed, pitot_only)
        extra["world"] = {"mismatches": list(scenario.world), "drawn": drawn}
    else:
        sensors = SensorSuite(gps_velocity_sigma_m_s=GPS_VELOCITY_SIGMA_M_S if pitot_only else 0.0)
        triplex = TriplexConfig()
    sensors = replace(sensors, air_rate_hz=campaign.air_rate_hz)
    streams, truth = simulated_flight_streams(flight, faults, seed, sensors, triplex)
    streams.probes = {name: streams.probes[name] for name in monitored}
    return streams, truth, manifest(seed, faults, **extra), flight.gravity


def streams_batch(streams, gravity: float, pitot_only: bool) -> tuple[StepBatch, ProbeLayout]:
    """Engine steps straight from a simulated run's streams (no log in between).

    Every probe sample lands on the IMU step at (or just after) its time; a pitot-only flight gets
    the GPS ground velocity held for 1 s, as :func:`adsmon.core.assemble.assemble` holds it; a
    flight from the ground its landed state, held.
    """
    from .core.assemble import held_velocity, hold

    t = streams.t_imu
    columns, fresh_cols = [], []
    for name in streams.probes:
        t_air, values, present = streams.probes[name]
        idx = np.searchsorted(t, t_air - 1e-9)
        for p in range(values.shape[0]):
            col, fresh = np.full(len(t), np.nan), np.zeros(len(t), dtype=bool)
            col[idx], fresh[idx] = values[p], present[p]
            columns.append(col)
            fresh_cols.append(fresh)
    velocity = held_velocity(streams.t_slow, streams.ground_velocity, t, 1.0) if pitot_only else None
    landed = None
    if "landed" in streams.extra:
        landed = hold(streams.t_slow, streams.extra["landed"].astype(float), t) > 0.5
    batch = StepBatch(
        t,
        streams.imu,
        streams.attitude[:, :2],
        np.ones(len(t), bool),
        np.stack(columns, 1),
        np.stack(fresh_cols, 1),
        np.full(len(t), gravity),
        velocity,
        landed,
        streams.attitude[:, 2],
    )
    return batch, ProbeLayout((3, 0, 0) if pitot_only else (3, 3, 3))


def tlog_batch(streams, config: EngineConfig | None = None):
    """Engine steps through the production path: the streams written as a .tlog
    (:func:`fault_injector.flightlog.write_triplex_tlog`), read back with
    :func:`adsmon.sources.read_log` and :func:`adsmon.core.assemble.assemble`.

    Returns
    -------
    adsmon.core.assemble.Assembly
    """
    import tempfile

    from fault_injector.flightlog import write_triplex_tlog

    from .core.assemble import assemble
    from .sources import read_log

    with tempfile.TemporaryDirectory(prefix="adsmon-eval-") as tmp:
        path = Path(tmp) / "flight.tlog"
        write_triplex_tlog(path, streams)
        # read_log's wall-clock budget guards a user's file against a hung parser; it is armed in
        # the main thread only. This file was just written by us: read it in a thread, so that a
        # busy machine does not fail the campaign.
        with concurrent.futures.ThreadPoolExecutor(1) as reader:
            recording = reader.submit(read_log, str(path)).result()
        return assemble(recording, config)


def simulated_run(campaign: Campaign, aircraft: str, scenario_name: str, seed: int) -> _Run | None:
    """One simulated flight of ``scenario_name`` with ``seed``'s noise and faults.

    None when a pitot-only flight (``NAME:pitot``) is asked for a fault on alpha or beta. Seeds
    that are multiples of ``campaign.tlog_every`` go through the production path
    (:func:`tlog_batch`), the others straight to engine steps (:func:`streams_batch`).
    """
    streams, truth, manifest, gravity = simulated_streams(campaign, aircraft, scenario_name, seed)
    if streams is None:
        return None
    pitot_only = aircraft.endswith(PITOT_ONLY)
    if campaign.tlog_every and seed % campaign.tlog_every == 0:
        assembly = tlog_batch(streams, campaign.config)
        batch, layout = assembly.batch, assembly.layout
        at = np.clip(np.searchsorted(truth[:, 0], batch.t - 1e-4), 0, len(truth) - 1)
        gps = None if batch.velocity is not None else autopilot_gps(streams, batch.t, seed)
        return _Run(batch, layout, {**manifest, "path": "tlog"}, truth[at, 1:4], gps)
    batch, layout = streams_batch(streams, gravity, pitot_only)
    gps = None if batch.velocity is not None else autopilot_gps(streams, batch.t, seed)
    return _Run(batch, layout, manifest, truth[:, 1:4], gps)


def autopilot_gps(streams, t: np.ndarray, seed: int) -> np.ndarray:
    """The GPS ground velocity an autopilot would have on a flight whose batch carries none (the
    flights with vanes, whose streams' ground velocity is noise-free): with the pitot-only flights'
    GPS noise (:data:`GPS_VELOCITY_SIGMA_M_S`, drawn per seed), held 1 s at each step."""
    from .core.assemble import held_velocity

    velocity = streams.ground_velocity
    rng = np.random.default_rng([seed, zlib.crc32(b"autopilot-gps")])
    velocity = velocity + rng.normal(0.0, GPS_VELOCITY_SIGMA_M_S, velocity.shape)
    return held_velocity(streams.t_slow, velocity, t, 1.0)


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


def voter_threshold_needed(batch: StepBatch, layout: ProbeLayout, confirmation_s: float) -> np.ndarray:
    """Per variable, the lowest disagreement threshold at which the median voter raises no alarm on
    ``batch``, with all its probes in and with any one of them out (SI; NaN where the variable has
    no probe).

    The voter isolates a probe whose distance to the median of the probes in stays above the
    threshold at every fresh sample for ``confirmation_s``: the threshold needed is the largest,
    over the probe's confirmation windows, of the smallest distance in the window. With all three
    probes in, each healthy probe is the median now and then, so that alone would allow a threshold
    near 0; once a faulty probe is out the median of the other two is their mean, which the
    threshold must tolerate too (or the voter blames the healthy pair after every isolation).

    Returns
    -------
    ndarray, shape (3,)
    """
    need = np.full(3, np.nan)
    var_of_column = layout.variable_index
    for v in range(3):
        cols = np.flatnonzero(var_of_column == v)
        if not len(cols):
            continue
        z = np.where(batch.probes_fresh[:, cols], batch.probes[:, cols], np.nan)
        rows = np.isfinite(z).any(axis=1)
        z, t = z[rows], batch.t[rows]
        subsets = [list(range(len(cols)))]
        if len(cols) >= 3:
            subsets += [[j for j in range(len(cols)) if j != out] for out in range(len(cols))]
        need[v] = 0.0
        for keep in subsets:
            distance = np.abs(z[:, keep] - np.nanmedian(z[:, keep], axis=1, keepdims=True))
            for j in range(len(keep)):
                need[v] = max(need[v], _confirmed_distance(t, distance[:, j], confirmation_s))
    return need


def _confirmed_distance(t: np.ndarray, distance: np.ndarray, confirmation_s: float) -> float:
    """The largest, over windows of ``confirmation_s`` of fresh samples, of the smallest distance."""
    ok = np.isfinite(distance)
    d, t = distance[ok], t[ok]
    end = np.searchsorted(t, t + confirmation_s - 1e-9)  # the first sample that confirms from i
    starts = np.flatnonzero(end < len(t))
    if not len(starts):
        return 0.0
    length = end[starts] - starts + 1
    span = int(length.max())
    padded = np.concatenate([d, np.full(span, np.inf)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, span)[starts]
    inside = np.arange(span)[None, :] < length[:, None]
    return float(np.where(inside, windows, np.inf).min(axis=1).max())


def _score_run(method: str, run: _Run, config: EngineConfig, voter: VoterConfig | None = None) -> dict | None:
    """One method on one run, scored; None for a method scored on airspeed alone
    (:data:`AIRSPEED_ONLY`) on a run whose faults are all on vanes."""
    batch = run.batch
    airspeed_only = method in AIRSPEED_ONLY
    if airspeed_only:
        faults = run.manifest["faults"]
        on_airspeed = [f for f in faults if f["variable"] == "tas"]
        if faults and not on_airspeed:
            return None
        run = replace(run, manifest={**run.manifest, "faults": on_airspeed})
    if method in AUTOPILOT_METHODS and batch.velocity is None and run.gps is not None:
        batch = replace(batch, velocity=run.gps)
    out = _engine(FdiEngine.name if method == AIRSPEED_EKF else method, run, config, voter).run(batch)
    t = run.batch.t
    events = [e.as_dict() for e in out.events if not airspeed_only or e.variable == "tas"]
    s = score(run.manifest, events, float(t[-1]), _probe_counts(run.layout))
    onsets = [f["t_start"] for f in run.manifest["faults"]]
    first_onset = min(onsets) if onsets else -math.inf
    sq, n = {}, {}
    var_of_column = run.layout.variable_index
    fresh_any = [run.batch.probes_fresh[:, var_of_column == v].any(axis=1) for v in range(3)]
    for v, name in enumerate(MONITORED):
        if not run.layout.counts[v] or (airspeed_only and name != "tas"):
            continue
        # The same stretch for every method: from the variable's first fault (its probes' error
        # before a method isolates them counts against it), else from the flight's first fault.
        on_v = [f["t_start"] for f in s["faults"] if f["variable"] == name]
        t_from = min(on_v) if on_v else first_onset
        given = given_value(out, v, config.settle_s)
        err = given - run.truth[:, v]
        keep = (t >= t_from) & np.isfinite(err) & fresh_any[v]
        sq[name], n[name] = float(np.sum(err[keep] ** 2)), int(keep.sum())
    return {
        "steps": len(t),
        "hours": float(t[-1] - t[0]) / 3600.0,
        "mismatch_hours": s["model_mismatch_s"] / 3600.0,
        "via_tlog": int(run.manifest.get("path") == "tlog"),
        "faults": [(f["type"], f["detected"], f["delay_s"]) for f in s["faults"]],
        "false_alarms": len(s["false_alarms"]),
        "correct": sum(s["correct_isolation"].values()),
        "variables": len(s["correct_isolation"]),
        "sq": sq,
        "n": n,
    }


def given_value(out: StepOutputs, v: int, settle_s: float = 0.0) -> np.ndarray:
    """What the crew is given for variable ``v``, shape (n,): the five-state model's estimate once it
    has settled (``settle_s`` after monitoring started: before that its IMU biases are still being
    learnt), else the fused value; the probes' median (``fused``, flagged) while no probe is healthy.
    Models without IMU states (the wind model's airspeed is a wind estimate's, not filtered by
    the kinematics; the voters) give their fused value."""
    fused, state = out.fused[:, v], out.state[:, v]
    if not np.isfinite(out.bias).any():
        return np.where(np.isfinite(fused), fused, state)
    settled = np.zeros(len(out.t), dtype=bool)
    starts = [e.t for e in out.events if e.kind == "monitoring_started"]
    stops = [e.t for e in out.events if e.kind == "monitoring_stopped"]
    for start in starts:
        end = min((t for t in stops if t > start), default=np.inf)
        settled |= (out.t >= start + settle_s) & (out.t < end)
    if not starts:  # a method without a monitored phase (the voters): its estimate throughout
        settled[:] = True
    use_fused = ((out.median[:, v] | ~settled) & np.isfinite(fused)) | ~np.isfinite(state)
    return np.where(use_fused, fused, state)


def _engine(method: str, run: _Run, config: EngineConfig, voter: VoterConfig | None = None):
    """The method on the run's model: a pitot-only real log with GPS gets the wind model.

    ``voter``: the tuned voter's thresholds (``median-voter-tuned``).
    """
    if method == MedianVoter.name:
        return MedianVoter(run.layout)
    if method == TUNED_VOTER:
        return MedianVoter(run.layout, voter)
    if method == Px4AirspeedValidator.name:
        return Px4AirspeedValidator(run.layout)
    if method == ArduPilotAirspeedHealth.name:
        return ArduPilotAirspeedHealth(run.layout)
    return engine_for(run.layout, run.batch.velocity is not None, config, plain=method == PlainEkf.name)


def _probe_counts(layout: ProbeLayout) -> dict[str, int]:
    return {name: c for name, c in zip(MONITORED, layout.counts) if c}


@dataclass(frozen=True)
class _Task:
    kind: str  # "sim" or "real"
    flight: str  # aircraft name or log path
    scenario: str
    seeds: tuple[int, ...]


def _label(task: _Task) -> str:
    return task.flight if task.kind == "sim" else f"real:{Path(task.flight).name}"


#: The tuned voter while its thresholds are being found: no threshold, so no alarm (on a
#: fault-free flight its output is then the same as with the tuned thresholds: the median of all).
_UNTUNED = VoterConfig(tas=math.inf, alpha=math.inf, beta=math.inf)


def _run_task(
    campaign: Campaign, task: _Task, voters: dict[str, VoterConfig] | None = None
) -> tuple[list[tuple[str, str, str, dict]], np.ndarray]:
    """Every method on every seed of one task; and per variable the largest voter threshold its
    runs needed to raise no alarm (NaN where none: see :func:`voter_threshold_needed`)."""
    results = []
    label = _label(task)
    voter = _UNTUNED if voters is None else voters.get(label, VoterConfig())
    need = np.full(3, np.nan)
    for seed in task.seeds:
        if task.kind == "sim":
            run = simulated_run(campaign, task.flight, task.scenario, seed)
        else:
            run = real_run(campaign, task.flight, task.scenario, seed)
        if run is None:
            break
        if TUNED_VOTER in campaign.methods and SCENARIOS[task.scenario].fault_free:
            need = np.fmax(need, voter_threshold_needed(run.batch, run.layout, voter.confirmation_s))
        for method in campaign.methods:
            r = _score_run(method, run, campaign.config, voter)
            if r is None:
                continue
            if method == TUNED_VOTER and voters is not None:
                r["voter"] = {name: getattr(voter, name) for name in MONITORED}
            results.append((method, label, task.scenario, r))
    return results, need


def _tasks(campaign: Campaign) -> list[_Task]:
    tasks = []
    for aircraft in campaign.aircraft:
        for scenario in campaign.scenarios:
            tasks.append(_Task("sim", aircraft, scenario, campaign.seeds))
    for path in campaign.real_logs:
        for scenario in campaign.scenarios:
            tasks.append(_Task("real", str(path), scenario, campaign.seeds))
    return tasks


def prepare_flights(campaign: Campaign, map_tasks: MapTasks | None = None) -> int:
    """Fly (or find in the cache) every simulated flight the campaign needs; returns how many.

    ``map_tasks``: as for :func:`run_campaign` (the flights are then flown by the workers, each
    into its own machine's cache)."""
    specs = {
        flight_spec(campaign, a, SCENARIOS[s], seed)
        for a in campaign.aircraft
        for s in campaign.scenarios
        for seed in (campaign.seeds if SCENARIOS[s].world else campaign.seeds[:1])
        if flyable(a, SCENARIOS[s])
    }
    if map_tasks is not None:
        list(map_tasks(_fly, list(specs), [campaign.cache_dir] * len(specs)))
    elif campaign.workers > 1 and campaign.cache_dir is not None and len(specs) > 1:
        with concurrent.futures.ProcessPoolExecutor(campaign.workers) as pool:
            list(pool.map(_simulated, specs, [campaign.cache_dir] * len(specs)))
    else:
        for spec in specs:
            _simulated(spec, campaign.cache_dir)
    return len(specs)


def _fly(spec, cache_dir: str | None) -> None:
    """Fly a flight into the cache (a task: the flight itself stays where it was flown)."""
    _simulated(spec, cache_dir)


def tuned_voter_config(need: np.ndarray) -> VoterConfig:
    """The tuned voter's thresholds from what the fault-free flights needed (per variable, SI);
    a variable no fault-free flight measured keeps the default threshold."""
    default = VoterConfig()
    values = [
        float(need[v]) if np.isfinite(need[v]) else getattr(default, name) for v, name in enumerate(MONITORED)
    ]
    return replace(default, **dict(zip(MONITORED, values)))


def run_campaign(
    campaign: Campaign,
    progress: Callable[[int, int], None] | None = None,
    map_tasks: MapTasks | None = None,
) -> list[Row]:
    """Every method on every flight, scenario and seed; one :class:`Row` per (method, flight, scenario).

    The tasks (one per flight and scenario, every seed) run on ``campaign.workers`` local processes,
    or through ``map_tasks(function, *iterables)``, which gives their results in order (a Dask
    cluster: :func:`adsmon.fleet.cluster.task_mapper`).

    Raises
    ------
    adsmon.sources.SourceError, adsmon.core.assemble.NotMonitorableError
        A real log cannot be read or monitored (one line).
    """
    prepare_flights(campaign, map_tasks)
    tasks = _tasks(campaign)
    total = len(tasks)
    rows: dict[tuple[str, str, str], Row] = {}
    done = 0

    def collect(results) -> None:
        nonlocal done
        for method, flight, scenario, r in results:
            rows.setdefault((method, flight, scenario), Row(method, flight, scenario)).add_run(r)
        done += 1
        if progress is not None:
            progress(done, total)

    def run_all(chosen: list[_Task], voters: dict[str, VoterConfig] | None):
        if map_tasks is not None:
            yield from map_tasks(_run_task, [campaign] * len(chosen), chosen, [voters] * len(chosen))
        elif campaign.workers > 1 and len(chosen) > 1:
            with concurrent.futures.ProcessPoolExecutor(campaign.workers) as pool:
                yield from pool.map(_run_task, [campaign] * len(chosen), chosen, [voters] * len(chosen))
        else:
            for task in chosen:
                yield _run_task(campaign, task, voters)

    voters = None
    if TUNED_VOTER in campaign.methods:
        # First pass: the fault-free flights, which set the tuned voter's thresholds per flight kind.
        fault_free = [task for task in tasks if SCENARIOS[task.scenario].fault_free]
        tasks = [task for task in tasks if not SCENARIOS[task.scenario].fault_free]
        needed: dict[str, np.ndarray] = {}
        for task, (results, need) in zip(fault_free, run_all(fault_free, None)):
            collect(results)
            label = _label(task)
            needed[label] = np.fmax(needed.get(label, np.full(3, np.nan)), need)
        voters = {label: tuned_voter_config(need) for label, need in needed.items()}
        # Its fault-free rows ran untuned (no alarm, the median of all: what the tuned one gives).
        for (method, flight, _), row in rows.items():
            if method == TUNED_VOTER and flight in voters:
                row.voter = {name: getattr(voters[flight], name) for name in MONITORED}
    for results, _ in run_all(tasks, voters):
        collect(results)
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
        "| FAR /h | flights with alarm | correct isolation | RMS tas m/s | RMS alpha deg | RMS beta deg "
        "| model mismatch share |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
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
            f"| {_fmt(s['rms_alpha_deg'], '.2f')} | {_fmt(s['rms_beta_deg'], '.2f')} "
            f"| {_fmt(s['model_mismatch_share'], '.0%')} |"
        )
    return "\n".join(lines)


def summary_table(rows: list[Row]) -> str:
    """Per method, over the simulated flights and per real log (and pitot-only aircraft), the world
    rows apart: faults detected, correct isolation, false alarms and model-mismatch time on
    fault-free flights."""
    pooled: dict[tuple[str, str], tuple[Row, Row]] = {}
    for r in rows:
        kind = r.flight if r.flight.startswith("real:") or r.flight.endswith(PITOT_ONLY) else "simulated"
        if SCENARIOS[r.scenario].world:
            kind = f"world {r.flight}" if r.flight.endswith(PITOT_ONLY) else "world"
        every, fault_free = pooled.setdefault(
            (r.method, kind), (Row(r.method, kind, ""), Row(r.method, kind, ""))
        )
        every.add(r)
        if SCENARIOS[r.scenario].fault_free:
            fault_free.add(r)
    lines = [
        "| method | flights | faults detected | median delay s | correct isolation "
        "| fault-free flights with alarm | FAR /h (fault-free) | model mismatch share (fault-free) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (method, kind), (every, fault_free) in pooled.items():
        s, ff = every.summary(), fault_free.summary()
        lines.append(
            f"| {method} | {kind} | {every.detected}/{every.faults} | {_fmt(s['delay_median_s'], '.2f')} "
            f"| {_fmt(s['correct_isolation_rate'], '.0%')} "
            f"| {fault_free.flights_with_alarm}/{fault_free.flights} "
            f"| {_fmt(ff['false_alarms_per_hour'], '.0f')} | {_fmt(ff['model_mismatch_share'], '.0%')} |"
        )
    return "\n".join(lines)
