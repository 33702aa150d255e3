"""The pitot-only wind model: on a JSBSim flight in a known wind, and on real airborne logs."""

from __future__ import annotations

import numpy as np
import pytest

from adsmon.core import monitor, wind
from adsmon.core.engine import FdiEngine
from adsmon.core.models import engine_for, model_name
from adsmon.core.types import ProbeLayout, StepBatch
from adsmon.core.wind import MODEL_NAME, PlainWindEkf, WindEkf, airspeed, airspeed_jacobian
from adsmon.evaluate import Campaign, _engine, real_run, simulated_run, world_campaign
from adsmon.service import Injection, analyze_log
from fault_injector.simulate import FlightSpec, simulate

from .conftest import SHARED_LOGS

LAYOUT = ProbeLayout((3, 0, 0))
WIND = (8.0, -5.0)  # m/s north, east
ALFA_CLEAN = [
    "alfa_2018-07-30-16-29-45.tlog",
    "alfa_2018-07-30-16-39-00_3_nofailure.tlog",
    "alfa_2018-07-30-17-10-45.tlog",
    "alfa_2018-07-30-17-36-35.tlog",
]


@pytest.fixture(scope="module")
def flight():
    """A c172p in a 25 deg banked turn (10-50 s) in a steady wind (blowing for 30 s before)."""
    spec = FlightSpec(
        aircraft="c172p", seconds=60.0, manoeuvre="turn", rate_hz=50.0,
        wind_north_m_s=WIND[0], wind_east_m_s=WIND[1], settle_s=30.0,
    )  # fmt: skip
    return simulate(spec)


def pitot_batch(flight, seed=1, offsets=None):
    """Three pitots at 25 Hz (0.1 m/s noise each), GPS velocity at 10 Hz (0.1 m/s), held."""
    rng = np.random.default_rng(seed)
    t, n = flight.t, len(flight.t)
    fresh = np.zeros((n, 3), dtype=bool)
    fresh[::2] = True
    probes = flight.state[:, :1] + rng.normal(0, 0.1, (n, 3))
    if offsets is not None:
        probes += offsets(t)
    gps = flight.ground_velocity + rng.normal(0, 0.1, (n, 3))
    held = gps[(np.arange(n) // 5) * 5]
    return StepBatch(
        t, flight.imu, flight.state[:, 3:5], np.ones(n, bool), probes, fresh, np.full(n, flight.gravity), held
    )


def test_airspeed_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    out = np.zeros(2)
    for _ in range(200):
        wind, velocity = rng.normal(0, 10, 2), rng.normal(0, 30, 3)
        airspeed_jacobian(wind, velocity, out)
        for i in range(2):
            step = np.zeros(2)
            step[i] = 1e-6
            numeric = (airspeed(wind + step, velocity) - airspeed(wind - step, velocity)) / 2e-6
            assert abs(numeric - out[i]) < 1e-6


def test_fault_free_turn_no_isolation_and_the_wind_is_found(flight):
    engine = WindEkf(LAYOUT)
    batch = pitot_batch(flight)
    out = engine.run(batch)
    assert not [e for e in out.events if e.kind == "isolated"]
    counts = engine.counts  # every reading had a ground velocity: used, or before the phase's 1 s hold
    assert counts["air_used"] + counts["air_not_monitored"] == batch.probes_fresh.sum()
    assert counts["air_not_monitored"] < 0.05 * batch.probes_fresh.sum()
    assert engine.counts["air_without_ground_velocity"] == 0
    assert np.hypot(*(engine.wind - WIND)) < 1.0  # the turn makes both components observable
    late = flight.t > 30.0
    assert np.sqrt(np.nanmean((out.state[late, 0] - flight.state[late, 0]) ** 2)) < 0.3


def test_a_biased_pitot_is_isolated_and_the_others_carry_on(flight):
    def bias(t):
        off = np.zeros((len(t), 3))
        off[t >= 30.0, 1] = 3.0
        return off

    out = WindEkf(LAYOUT).run(pitot_batch(flight, seed=2, offsets=bias))
    isolated = [(e.probe, e.t) for e in out.events if e.kind == "isolated"]
    assert [p for p, _ in isolated] == [2]
    assert 30.0 <= isolated[0][1] < 32.0
    after = flight.t > isolated[0][1]
    fused = out.fused[after, 0]
    ok = np.isfinite(fused)
    assert np.sqrt(np.mean((fused[ok] - flight.state[after, 0][ok]) ** 2)) < 0.3


def test_a_sudden_common_step_is_a_model_mismatch_not_three_isolations(flight):
    """Every pitot 8 m/s low from 15 s: at that instant the same as a gust front. The probes agree
    with each other, so the model is suspected first (DESIGN.md), not every probe."""

    def low(t):
        return np.where(t[:, None] >= 15.0, -8.0, 0.0) * np.ones((1, 3))

    out = WindEkf(LAYOUT).run(pitot_batch(flight, seed=3, offsets=low))
    mismatch = [e for e in out.events if e.kind == "model_mismatch"]
    assert mismatch and 15.0 <= mismatch[0].t < 16.0 and mismatch[0].variable == "tas"
    assert not [e for e in out.events if e.kind == "isolated" and e.detail != "common_mode"]


def test_plain_baseline_never_isolates(flight):
    def bias(t):
        off = np.zeros((len(t), 3))
        off[t >= 30.0, 0] = 5.0
        return off

    out = PlainWindEkf(LAYOUT).run(pitot_batch(flight, offsets=bias))
    assert [e.kind for e in out.events] == ["monitoring_started"]


def test_the_model_is_chosen_from_what_the_source_carries():
    assert isinstance(engine_for(ProbeLayout((3, 0, 0)), True), WindEkf)
    assert not isinstance(engine_for(ProbeLayout((3, 0, 0)), False), (FdiEngine, WindEkf))  # no GPS
    assert isinstance(engine_for(ProbeLayout((3, 3, 0)), True), FdiEngine)  # vanes: five-state
    assert model_name(ProbeLayout((1, 0, 0)), True) == MODEL_NAME


@pytest.mark.parametrize("name", ALFA_CLEAN)
def test_real_flights_fault_free_and_two_noisy_emulated_pitots(name):
    log = SHARED_LOGS / name
    clean = analyze_log(log, injection=Injection("none"))
    assert clean["model"] == MODEL_NAME
    assert not clean["isolations"], clean["isolations"]
    noisy = analyze_log(log, injection=Injection("table1-3"))
    assert sorted({(i["variable"], i["probe"]) for i in noisy["isolations"]}) == [("tas", 1), ("tas", 2)]


def test_real_stuck_at_zero_pitot_is_caught():
    """ALFA's pitot reads 0 all flight while the autopilot calls it healthy: no vote could tell."""
    report = analyze_log(SHARED_LOGS / "alfa_2018-10-05-15-52-12_1_airspeed_reads_zero.tlog")
    assert report["model"] == MODEL_NAME
    kinds = [(e["kind"], e.get("variable"), e.get("probe")) for e in report["events"]]
    assert ("isolated", "tas", 1) in kinds and ("variable_lost", "tas", None) in kinds[:3]


@pytest.mark.parametrize("name", ALFA_CLEAN)
def test_real_wind_estimate_agrees_with_the_autopilots(name):
    """ArduPilot's own EKF logs its wind (WIND: speed, and the direction it blows from)."""
    import math

    from pymavlink import mavutil

    from adsmon.core.assemble import assemble
    from adsmon.sources import read_log

    path = SHARED_LOGS / name
    assembly = assemble(read_log(path))
    engine = WindEkf(assembly.layout)
    engine.run(assembly.batch)
    log = mavutil.mavlogfile(str(path))
    last = None
    while (m := log.recv_match(type="WIND")) is not None:
        last = m
    log.close()
    frm = math.radians(last.direction)
    autopilot = np.array([-last.speed * math.cos(frm), -last.speed * math.sin(frm)])
    assert np.hypot(*(engine.wind - autopilot)) < 2.0, (engine.wind, autopilot)


def _first_common_mode_alarm(
    imu_driven,
    seed,
    runaway_from_s,
    spread=0.5,
    rate=1.0,
    runaway_to_s=np.inf,
    seconds=60.0,
    witness_share=None,
    witness_noise=1.0,
    corrections_see_it=True,
):
    """The common-mode test fed ``seconds`` of bumpy corrections at 10 Hz (1-s buckets spread
    ``spread`` m/s; 0.5 is enough that the test waits for the usual rate) and, from
    ``runaway_from_s`` to ``runaway_to_s``, a common runaway of ``rate`` m/s a second; the first
    time it fires (s), or None.

    ``witness_share``: a witness of the model's error is read too (white noise ``witness_noise``
    m/s per sample), which sees that share of the runaway (None: no witness); the model's value
    moves with the runaway. ``corrections_see_it=False``: the runaway reaches the value without
    showing in the corrections (the five-state model's accelerometer bias state took it)."""
    rng = np.random.default_rng(seed)
    arrays = monitor.MonitorState(1, 2).arrays
    buckets, cm, base, wit = arrays[31], arrays[32], arrays[33], arrays[35]
    for k in range(int(round(10 * seconds))):
        t = 0.1 * k
        running = runaway_from_s <= t < runaway_to_s
        error = rate * (min(t, runaway_to_s) - runaway_from_s) if t >= runaway_from_s else 0.0
        step = 0.1 * rate if running and corrections_see_it else 0.0
        correction = rng.normal(0.0, spread / np.sqrt(10.0)) + step
        witness, value = np.nan, 60.0 + error
        if witness_share is not None:
            witness = witness_share * error + rng.normal(0.0, witness_noise)
        if monitor._common_mode(0, t, correction, buckets, cm, base, 10.0, imu_driven, witness, value, wit):
            return t
    return None


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_witness_that_sees_the_runaway_finds_it_without_waiting_for_the_usual_rate(seed):
    """Bumpy air, every pitot running away from 25 s at 1 m/s a second, the corrections not
    showing it (the five-state model's accelerometer bias state took it): with a witness that
    sees the model's error (the lift relation's airspeed), it is found once the witness has moved
    beyond the limit over the window, before the usual rate is known (40 s); a witness that moves
    against the value, one too noisy to tell, or no runaway, raises nothing."""
    hidden = dict(corrections_see_it=False, spread=1.0, seconds=45.0)
    assert _first_common_mode_alarm(True, seed, 25.0, **hidden) is None
    found = _first_common_mode_alarm(True, seed, 25.0, witness_share=1.0, **hidden)
    assert found is not None and 35.0 < found < 40.0
    assert _first_common_mode_alarm(True, seed, 25.0, witness_share=-1.0, **hidden) is None
    # A witness too noisy to tell (60 m/s a sample: its bucket means spread 19 m/s) sees the
    # runaway, but not beyond its own noise: nothing.
    noisy = dict(witness_share=1.0, witness_noise=60.0)
    assert _first_common_mode_alarm(True, seed, 25.0, **noisy, **hidden) is None
    assert _first_common_mode_alarm(True, seed, np.inf, witness_share=1.0, **hidden) is None


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_in_bumpy_air_a_runaway_does_not_teach_the_wind_models_usual_rate(seed):
    """A runaway of every pitot that starts before the usual rate is known: in bumpy air the wind
    model learns no usual rate, so the runaway is found once the test judges (once the window is
    full, or, in air it finds bumpy, at 30 s, once CM_WIND_BASE_MIN buckets have left the window:
    the five-state model would wait to 40 s); a model that integrates the IMU learns the rate (its
    biases leave such rates), and there the runaway hides in it. Bumpy air with no runaway: no
    alarm either way."""
    assert monitor.CM_WIND_BASE_MIN < monitor.CM_BASE_MIN
    assert 20.0 <= _first_common_mode_alarm(False, seed, 5.0) <= 31.0
    assert _first_common_mode_alarm(True, seed, 5.0) is None
    assert _first_common_mode_alarm(False, seed, np.inf) is None
    assert _first_common_mode_alarm(True, seed, np.inf) is None


def test_in_bumpy_air_the_wind_model_takes_no_usual_rate_from_its_wind_settling():
    """Bumpy air (1-s buckets alternating by +-0.6 m/s), the wind estimate settling for 40 s (0.4 m/s
    a second, 8 m/s a window: inside the 10-11 m/s limit), then a wind easing by 0.3 m/s a second: a
    model that integrates the IMU takes the settling for its usual rate and, once it counts, the
    easing for a common error of 14 m/s; the wind model learns no rate in bumpy air and sees 6 m/s,
    a wind (c172p:pitot light turbulence seed 40 had so isolated its three pitots). In calm air it
    learns the rate too."""

    def first_alarm(imu_driven, bump_m_s=0.6):
        arrays = monitor.MonitorState(1, 2).arrays
        buckets, cm, base, wit = arrays[31], arrays[32], arrays[33], arrays[35]
        for k in range(600):
            t = 0.1 * k
            bump = bump_m_s if (k // 10) % 2 == 0 else -bump_m_s
            correction = (0.4 if t < 40.0 else -0.3) / 10.0 + bump / 10.0
            if monitor._common_mode(
                0, t, correction, buckets, cm, base, 10.0, imu_driven, np.nan, np.nan, wit
            ):
                return t
        return None

    five_state = first_alarm(True)
    assert five_state is not None and five_state > 40.0
    assert first_alarm(False) is None
    assert first_alarm(False, bump_m_s=0.0) is not None


def test_probes_held_out_on_the_witnesss_word_are_released_when_they_read_its_value_or_it_goes_stale():
    """Held out (isolated as common mode on the witness's word): the probes stay out while their
    median is off the witness's value (the model less the witness), come back to the usual
    re-admission once it is within a quarter of the limit (smoothed), and also once the witness
    has not been read for CM_HOLD_STALE_S (its fit, which does not learn meanwhile, is stale)."""
    state = monitor.MonitorState(3, 5)
    held_off, held = state.arrays[17], state.arrays[18]
    cols, z, valid, scratch = np.arange(3), np.array([40.0, 41.0, 40.5]), np.ones(3, bool), np.zeros(9)
    witness = np.full((2, 3), np.nan)

    def step(t, model_m_s, error_m_s):
        witness[0, 0], witness[1, 0] = error_m_s, model_m_s
        monitor._release(0, t, cols, 3, z, valid, witness, 10.0, held_off, held, scratch)
        return monitor.held_out(state.arrays, 0)

    held[0] = 0.0
    # The model at 40 m/s, the lift at 55: the probes (40.5) are 14.5 m/s off it: held.
    assert all(step(0.1 * k, 40.0, -15.0) for k in range(200))
    # The probes read what the lift says (within 0.5 m/s): released once the smoothing follows.
    released = [k for k in range(200) if not step(20.0 + 0.1 * k, 40.0, 0.0)]
    assert released and 5 < released[0] < 150
    # Held again, and the witness no longer read: released CM_HOLD_STALE_S after its last reading.
    held[0], held_off[0] = 50.0, np.nan
    step(50.0, 40.0, -15.0)
    assert step(50.0 + 0.5 * monitor.CM_HOLD_STALE_S, np.nan, np.nan)
    assert not step(50.0 + 1.01 * monitor.CM_HOLD_STALE_S, np.nan, np.nan)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_in_severe_air_the_common_mode_test_does_not_judge(seed):
    """A wind swinging one way for 15 s in severe air (buckets spread 4.5 m/s) sums like a runaway:
    c172p:pitot seed 44 of the campaign isolated its three pitots so. Not judged there; the same
    swing in moderate air (spread 2) is a common error beyond the air's spread, and found. The
    same early in a flight, with a slower swing."""
    swing = dict(runaway_from_s=130.0, runaway_to_s=145.0, rate=6.0, seconds=150.0)
    assert 2.0 < monitor.CM_SEVERE_SPREAD < 4.5
    assert _first_common_mode_alarm(False, seed, spread=4.5, **swing) is None
    assert _first_common_mode_alarm(False, seed, spread=2.0, **swing) is not None
    # Early in a flight, before CM_BASE_MIN buckets have left the window (the wind model judges
    # from CM_WIND_BASE_MIN), its severe air is told by the window's own spread.
    early = dict(runaway_from_s=22.0, runaway_to_s=37.0, seconds=40.0)
    assert _first_common_mode_alarm(False, seed, spread=4.5, rate=6.0, **early) is None
    found = _first_common_mode_alarm(False, seed, spread=2.0, rate=2.0, **early)
    assert found is not None and found < monitor.CM_BUCKETS + monitor.CM_BASE_MIN


def test_a_window_in_which_the_airflow_turned_is_judged_against_a_wider_spread():
    """``H`` kept once a second: a turn of 40 deg within the last 20 s flags the window, one of 20
    deg or one that left the window does not; a data gap (which clears what was kept) flags it
    until 20 s have been kept again. The long window's flag (40 s) the same over its own seconds.
    A flagged window's sums count as CM_WIND_TURN_SUM_BUCKETS independent buckets, a straight
    one's as CM_WIND_SUM_BUCKETS."""

    def turned(turn_deg, turn_at_s, now_s=130.0, gap_at_s=None, long=False):
        ring = np.full((wind.H_RING + 1, 3), np.nan)
        mon = monitor.MonitorState(3, 50).arrays
        H = np.zeros(2)
        for k in range(int(10 * (now_s - 100.0)) + 1):
            tk = 100.0 + 0.1 * k
            if gap_at_s is not None and abs(tk - gap_at_s) < 0.05:
                ring[:, 2] = np.nan  # what a data gap's restart (_restart_windows) does to it
            track = np.radians(turn_deg) if tk >= turn_at_s else 0.0
            H[:] = -np.cos(track), -np.sin(track)
            wind._held_turned(tk, H, ring, mon)
        return wind._windows_turned(now_s, H, ring)[int(long)]

    assert turned(40.0, 120.0)
    assert not turned(20.0, 120.0)
    assert not turned(40.0, 105.0)  # 25 s ago: the window has only the new course
    assert turned(40.0, 105.0, now_s=140.0, long=True)  # ... but the long window (40 s) has both
    assert not turned(0.0, 105.0, now_s=140.0, long=True)
    assert not turned(40.0, 105.0, now_s=150.0, long=True)
    assert turned(40.0, 120.0, long=True)
    assert turned(0.0, 120.0, now_s=150.0, gap_at_s=115.0, long=True)
    assert not turned(0.0, 120.0, now_s=150.0, gap_at_s=115.0)  # 35 s kept since: the window's 20
    assert turned(0.0, 120.0, gap_at_s=120.0)
    assert not turned(0.0, 120.0, gap_at_s=109.0)
    cm = monitor.MonitorState(1, 2).arrays[32]
    cm[0, 6] = 1.5**2
    straight = monitor._turbulence_limit(0, cm, False)
    in_turn = monitor._turbulence_limit(0, cm, False, True)
    sigma = monitor.CM_TURBULENCE_SIGMAS * 1.5
    np.testing.assert_allclose(straight, sigma * np.sqrt(monitor.CM_WIND_SUM_BUCKETS))
    np.testing.assert_allclose(in_turn, sigma * np.sqrt(monitor.CM_WIND_TURN_SUM_BUCKETS))
    assert straight < in_turn
    assert monitor._turbulence_limit(0, cm, True, True) == monitor._turbulence_limit(0, cm, True)


def test_in_bumpy_air_flying_straight_the_wind_model_finds_a_slow_runaway_over_40_s():
    """Bumpy air as the wind model sees it: its corrections are the changes of a wind that comes
    back (a gust of 2 m/s every 4 s: 1-s buckets spread about 2.1 m/s, any window's sum within
    4 m/s), so its sums spread no more over 40 s than over 20. Every pitot running away from 10 s
    at 0.88 m/s a second sums to 17.6 m/s in 20 s, inside the window's limit (about 25 m/s), and
    beyond the long window's (about 28 m/s) as soon as 40 buckets have closed, where the airflow
    kept its direction over them: not over a turned long window, not from buckets of before the
    window last started again (it starts again at 20 s: not before 60 s), and no alarm without
    the runaway."""

    def first_alarm(long_straight, rate=0.88, restart_at_s=None):
        arrays = monitor.MonitorState(1, 2).arrays
        buckets, cm, base, wit = arrays[31], arrays[32], arrays[33], arrays[35]
        gust = 0.0
        for k in range(700):
            t = 0.1 * k
            if restart_at_s is not None and abs(t - restart_at_s) < 0.05:
                cm[0, 0] = np.nan  # what an isolation does to the window (cm[v, 3] goes on)
            before, gust = gust, 2.0 * np.sin(2.0 * np.pi * t / 4.0 + 0.3)
            correction = gust - before + (0.1 * rate if t >= 10.0 else 0.0)
            if monitor._common_mode(
                0, t, correction, buckets, cm, base, 10.0, False, np.nan, np.nan, wit, False, long_straight
            ):
                return t
        return None

    found = first_alarm(True)
    assert found is not None and monitor.CM_WIND_LONG_BUCKETS <= found < 50.0
    assert first_alarm(False) is None
    assert first_alarm(True, rate=0.0) is None
    again = first_alarm(True, restart_at_s=20.0)
    assert again is not None and 20.0 + monitor.CM_WIND_LONG_BUCKETS <= again < 70.0


def test_a_new_monitored_phase_forgets_the_air_it_judged_severe():
    """The spread of the buckets that left the window is the air of this phase only."""
    state = monitor.MonitorState(1, 2)
    cm = state.arrays[32]
    cm[:, 8] = 30.0
    monitor.restart_calibration(state.arrays)
    assert (cm[:, 8] == 0.0).all()


@pytest.fixture(scope="module")
def world_cache(world_flights):
    return world_flights


@pytest.mark.parametrize(("level", "seed"), [("light", 2), ("light", 17), ("moderate", 0)])
def test_in_turbulence_a_runaway_of_every_pitot_is_found_by_the_wind_model(world_cache, level, seed):
    """A real JSBSim c172p flight with pitots and GPS only, in turbulence with every world
    mismatch, every pitot running away together at 1 m/s a second: the three pitots are isolated
    as common mode. Light seed 2 was missed while the wind model learnt a usual rate in bumpy air;
    light seed 17 is missed, with the rate learnt in calm air only, when its window sums, which a
    gust takes back, are judged against the spread of 20 independent buckets. Moderate seed 0
    (from 17 s, flying straight) was missed while the window was judged as 16 buckets and only
    once 20 buckets had left it (from 52 s of the 60, when the runaway had left the window)."""
    campaign = world_campaign(cache_dir=world_cache)
    run = simulated_run(campaign, "c172p:pitot", f"world-turb-{level}-triple-pitot", seed)
    onset = min(f["t_start"] for f in run.manifest["faults"])
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    isolated = [e for e in out.events if e.kind == "isolated"]
    assert len({e.probe for e in isolated}) == 3
    assert all(e.detail == "common_mode" and e.t > onset for e in isolated)


@pytest.mark.parametrize(
    ("scenario", "seed"), [("world-turb-moderate-none", 141), ("world-turb-light-none", 40)]
)
def test_in_turbulence_a_wind_estimate_settling_is_no_common_error(world_cache, scenario, seed):
    """Fault-free c172p:pitot flights in turbulence. Moderate, seed 141: the wind estimate, which
    only the speed observes, slid 20 m/s off and settled as the aircraft turned 35 deg in 20 s, and
    its window summed 23 m/s: counted as 10 or 12 independent buckets, the air's spread called that
    a common error; as 16, it is not (since session 18, 16 in a window with a turn, 9 elsewhere).
    Light, seed 40: a usual rate learnt from the wind's first settling had turned a later 5 m/s
    into 16."""
    campaign = world_campaign(cache_dir=world_cache)
    run = simulated_run(campaign, "c172p:pitot", scenario, seed)
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    assert not [e for e in out.events if e.kind == "isolated"]


def test_the_wind_starts_from_the_heading_where_there_is_one():
    """No sideslip: the air moves along the heading, so the wind is the ground velocity less the
    horizontal airspeed along it; without a heading, along the track (no cross wind)."""
    v, tas, p0 = np.array([30.0, 10.0, -2.0]), 35.0, 100.0
    heading = np.radians(40.0)
    x, P = np.zeros(2), np.zeros((2, 2))
    wind._start_wind(x, P, v, tas, p0, heading)
    h = np.sqrt(tas**2 - v[2] ** 2)
    np.testing.assert_allclose(x, v[:2] - h * np.array([np.cos(heading), np.sin(heading)]))
    np.testing.assert_allclose(airspeed(x, v), tas)
    wind._start_wind(x, P, v, tas, p0, np.nan)
    along = v[:2] / np.hypot(*v[:2])
    assert abs(x[0] * along[1] - x[1] * along[0]) < 1e-12  # no cross component
    np.testing.assert_allclose(airspeed(x, v), tas)
    np.testing.assert_allclose(P, np.diag([p0, p0]))


#: Seconds of the flight of :func:`_turn_flags`: its dispute outlasts what the ring keeps.
TURN_FLIGHT_S = 8 + wind.H_RING + 10


def _turn_flags(turn_deg):
    """``_held_turned`` over TURN_FLIGHT_S of flight: a dispute begins at 8 s and lasts to the end
    (longer than the ring keeps), the airflow turns ``turn_deg`` from 16 to 19 s. The flags, one a
    step."""
    mon = monitor.MonitorState(3, 50).arrays
    ring = np.full((wind.H_RING + 1, 3), np.nan)
    flags = []
    for k in range(10 * TURN_FLIGHT_S + 1):
        tk = 100.0 + 0.1 * k
        track = np.radians(turn_deg) * min(max(tk - 116.0, 0.0) / 3.0, 1.0)
        if tk >= 108.0 and mon[37][0, monitor.HV_DISPUTE] == 0.0:
            mon[37][0, monitor.HV_DISPUTE], mon[37][0, monitor.HV_SINCE] = 1.0, tk
        wind._held_turned(tk, -np.array([np.cos(track), np.sin(track)]), ring, mon)
        flags.append(mon[37][0, monitor.HV_TURNED])
    return flags


def test_a_dispute_is_not_settled_by_the_held_wind_once_the_airflow_turned():
    """The held prediction settles a dispute of the pitots while the airflow keeps its direction
    since the reference (6 s before the dispute, kept while the dispute lasts); a 30 deg turn ends
    that, a 10 deg one does not; without 6 s of history there is no reference."""
    straight, small, turned = _turn_flags(0.0), _turn_flags(10.0), _turn_flags(30.0)
    assert straight[:60] == [1.0] * 60  # the first 6 s: no reference yet
    assert set(straight[61:]) == {0.0}  # the reference kept while the ring turned over
    assert set(small[160:]) == {0.0}
    assert turned[160:170] == [0.0] * 10 and set(turned[200:]) == {1.0}  # the reference was kept


def test_the_wind_model_decides_the_same_on_a_flight_run_in_pieces(world_cache):
    """What the wind model keeps between calls (its wind, the monitor, the held readings' history
    of ``H``) is its state: a flight run in pieces, as a live link or a long log is, gives the same
    isolations at the same steps as in one call (a drift pair, which the held wind settles)."""
    campaign = world_campaign(cache_dir=world_cache)
    run = simulated_run(campaign, "c172p:pitot", "world-drift-pair-slow", 1)
    whole = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    engine = _engine("adaptive-ekf", run, campaign.config)
    n, piece = len(run.batch), 700
    parts = [engine.run(run.batch.slice(i, min(i + piece, n))) for i in range(0, n, piece)]
    events = [(e.t, e.kind, e.probe) for p in parts for e in p.events]
    assert [(e.t, e.kind, e.probe) for e in whole.events] == events
    assert any(kind == "isolated" for _, kind, _ in events)
    np.testing.assert_array_equal(np.concatenate([p.isolated for p in parts]), whole.isolated)


@pytest.mark.parametrize("seed", [1])  # the c172p flight test_dispute flies (one cache a session)
def test_two_pitots_drifting_together_are_isolated_and_the_healthy_third_kept(world_cache, seed):
    """Issue 11: c172p:pitot with every world mismatch, two pitots drifting together at 0.05-0.3
    m/s a second. The wind estimate follows the pair, so the third's MSE rises first; the
    prediction with the wind held (the corrections since the reference taken off) shows who moved:
    the pair goes, the third stays (it was isolated on 48 of 50 such flights before)."""
    campaign = world_campaign(cache_dir=world_cache)
    run = simulated_run(campaign, "c172p:pitot", "world-drift-pair-slow", seed)
    faulty = {f["probe"] for f in run.manifest["faults"]}
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    assert len(faulty) == 2
    assert {e.probe for e in out.events if e.kind == "isolated"} == faulty


@pytest.mark.parametrize("seed", [22])
def test_one_drifting_pitot_in_a_climb_is_isolated_not_the_two_healthy_ones(world_cache, seed):
    """One pitot drifting while the c172p pulls up into a climb in a 13 m/s cross wind. Started
    along the track, the wind estimate was that cross wind off, and the climb moved the held
    prediction 1.3 m/s: the two healthy pitots looked the ones that moved. Started from the heading
    (1-5 deg off, as drawn), it is not."""
    campaign = world_campaign(cache_dir=world_cache)
    run = simulated_run(campaign, "c172p:pitot", "world-drift", seed)
    faulty = {f["probe"] for f in run.manifest["faults"]}
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    assert {e.probe for e in out.events if e.kind == "isolated"} == faulty


def test_on_a_real_flight_a_turn_keeps_the_held_wind_from_blaming_the_healthy_pitots():
    """ALFA 17-36-35, one pitot emulated drifting (seed 1): the dispute comes in a 40 deg turn at
    17 m/s, where the held wind's error moved the prediction 2.6 m/s; that settles nothing, and
    only the drifting pitot is isolated."""
    campaign = Campaign()
    run = real_run(campaign, str(SHARED_LOGS / "alfa_2018-07-30-17-36-35.tlog"), "drift", 1)
    faulty = {f["probe"] for f in run.manifest["faults"]}
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    isolated = {e.probe for e in out.events if e.kind == "isolated" and e.detail != "common_mode"}
    assert isolated == faulty


@pytest.mark.parametrize("seed", [2, 8])
def test_on_the_sitl_flight_a_turn_waits_and_the_drifting_pitot_alone_is_isolated(seed):
    """ArduPilot's SITL flight, one pitot emulated drifting 3 % over 20 s from 21-23 s. As the
    airflow turns (29.5 s) every pitot goes off the wind model while the drifting one parts slowly
    from the others: their MSEs then blamed a healthy pitot (both healthy ones on seed 8). The
    dispute waits (``LONE_WAIT_MAX_S``), and the drifting pitot alone is isolated after it."""
    campaign = Campaign()
    run = real_run(campaign, str(SHARED_LOGS / "ardupilot_plane_sitl_flight_simtruth.bin"), "drift", seed)
    faulty = {f["probe"] for f in run.manifest["faults"]}
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    isolated = {e.probe for e in out.events if e.kind == "isolated"}
    assert len(faulty) == 1
    assert isolated == faulty
