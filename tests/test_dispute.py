"""A dispute of every probe settled by the IMU's own prediction (the monitor's held readings)."""

from __future__ import annotations

import numpy as np
import pytest

from adsmon.core import monitor, wind
from adsmon.core.types import ProbeLayout
from adsmon.core.wind import WindEkf
from adsmon.evaluate import _engine, simulated_run, world_campaign

LAYOUT = ProbeLayout((3, 0, 0))


@pytest.fixture(scope="module")
def cache(world_flights):
    return world_flights


def faulty_and_isolated(cache, aircraft, scenario, seed, variable):
    """A world flight's faulty probes and the probes of ``variable`` the engine isolated."""
    campaign = world_campaign(cache_dir=cache)
    run = simulated_run(campaign, aircraft, scenario, seed)
    faulty = {f["probe"] for f in run.manifest["faults"]}
    events = _engine("adaptive-ekf", run, campaign.config).run(run.batch).events
    return faulty, {e.probe for e in events if e.kind == "isolated" and e.variable == variable}


@pytest.mark.parametrize(("aircraft", "seed"), [("c172p", 1), ("B747", 9), ("c172p", 28), ("B747", 45)])
def test_two_pitots_drifting_slowly_together_are_isolated_not_the_healthy_third(cache, aircraft, seed):
    """Real JSBSim flights with every world mismatch (IMU biases and noise, each probe its own noise),
    calm air, two pitots drifting together at 0.05-0.3 m/s per second: the model followed the pair
    and the healthy third was isolated 2-5 s after the onset (seeds 1 and 9 did so before the held
    verdict). Seeds 28 and 45 did so until the verdict judged a dispute of some probes and waited
    for the IMU (session 22): on 45 the noisier drifting pitot was in no dispute and steered the
    model alone; on 28 the healthy one's MSE crossed before the verdict had named anyone."""
    faulty, isolated = faulty_and_isolated(cache, aircraft, "world-drift-pair-slow", seed, "tas")
    assert len(faulty) == 2
    assert isolated == faulty


def held_state(moved, noise_sigma=0.1, q_gain=1.0, interval_s=0.04, pair_of_the_healthy=5.0):
    """A monitor of three pitots in a dispute of all: probe 1 against the agreeing pair 2, 3, each
    probe's held reading ``moved`` (m/s) from its reference; returns the arguments of
    ``_held_verdict``."""
    state = monitor.MonitorState(3, 50)
    mon = state.arrays
    n = 3
    mon[29][0, :n] = np.arange(n)
    mon[30][0] = n
    mon[37][0, monitor.HV_NOTED] = 1.0
    mon[36][:, monitor.H_REF] = 10.0
    mon[36][:, monitor.H_NOW] = 10.0 + np.asarray(moved)
    mon[8][:, 1] = interval_s
    pair_n = np.full((n, n), 1000, dtype=np.int64)
    pair_dis = np.zeros((n, n))
    pair_dis[0, 1] = pair_dis[0, 2] = pair_of_the_healthy
    window = np.full(n, 50, dtype=np.int64)
    return [
        0,
        mon[29][0],
        n,
        np.ones(n, dtype=np.bool_),
        np.zeros(n, dtype=np.bool_),
        pair_n,
        pair_dis,
        window,
        np.full(n, noise_sigma**2),
        np.array([q_gain, 1.0, 1.0]),
        10.0,
        mon,
    ]


def verdict(args):
    return monitor._held_verdict(*args)


def test_the_probes_that_held_their_course_with_the_imu_settle_the_dispute():
    assert verdict(held_state([0.02, 0.5, 0.45])) == 0b001  # the pair drifted
    assert verdict(held_state([0.5, -0.02, 0.03])) == 0b110  # the lone probe did
    # An isolated or unread probe has no say.
    args = held_state([0.02, 0.5, 3.0])
    args[4][2] = True
    assert verdict(args) == 0b001
    args = held_state([0.02, 0.5, np.nan])
    args[3][2] = False
    assert verdict(args) == 0b001


def test_no_verdict_in_bumpy_air():
    # The process-noise gain of turbulence: a gust moves every probe off the IMU's prediction.
    assert verdict(held_state([0.02, 0.5, 0.45], q_gain=1e3)) == 0
    # The corrections' buckets spread (the gain does not adapt while the probes disagree).
    args = held_state([0.02, 0.5, 0.45])
    args[-1][32][0, 6] = 1.0  # 1 (m/s)^2 per bucket: 4 sqrt(20) = 18 m/s over the window
    assert verdict(args) == 0


def test_no_verdict_when_the_movements_say_nothing():
    # Every probe moved alike (a gust front): nobody stayed.
    assert verdict(held_state([0.5, 0.48, 0.45])) == 0
    # One moved more than half the most, but within 3 standard deviations of its noise in a
    # movement (0.5 m/s per sample: 0.43 m/s): neither with those that stayed nor clearly off.
    assert verdict(held_state([0.02, 1.0, 0.4], noise_sigma=0.5)) == 0
    assert verdict(held_state([0.02, 1.0, 0.55], noise_sigma=0.5)) == 0b001
    # Movements within the probes' noise (1 m/s per sample, smoothed over half a second).
    assert verdict(held_state([0.02, 0.5, 0.45], noise_sigma=1.0)) == 0
    # Those that stayed disagree with each other, or have not been compared for a full window.
    assert verdict(held_state([0.02, 0.5, 0.2])) == 0
    assert verdict(held_state([0.02, 0.5, 0.2], pair_of_the_healthy=0.0)) == 0b101
    args = held_state([0.02, 0.5, 0.2], pair_of_the_healthy=0.0)
    args[5][0, 2] = 10
    assert verdict(args) == 0b101  # a pair not yet compared does not disagree
    # No reference (no history before the dispute began), or a model that notes no corrections.
    args = held_state([0.02, 0.5, 0.45])
    args[-1][36][:, monitor.H_REF] = np.nan
    assert verdict(args) == 0
    args = held_state([0.02, 0.5, 0.45])
    args[-1][37][0, monitor.HV_NOTED] = 0.0
    assert verdict(args) == 0
    # A prediction the model says is not to be trusted now (the wind model: the airflow turned).
    args = held_state([0.02, 0.5, 0.45])
    args[-1][37][0, monitor.HV_TURNED] = 1.0
    assert verdict(args) == 0


def test_a_verdict_counts_once_it_has_held_as_long_as_the_model_asks():
    """A biased probe's smoothed held reading on its way past the others reads "held its course"
    for a tenth of a second: on the wind model only a verdict that stays the same for 1 s counts;
    the five-state model asks for none."""
    mon = monitor.MonitorState(3, 50).arrays
    assert monitor._confirmed(0, 0.0, 0b001, mon) == 0b001
    mon = WindEkf(LAYOUT)._monitor.arrays
    t = np.arange(0.0, 3.0, 0.04)
    got = [monitor._confirmed(0, tk, 0b001 if tk < 0.1 or tk >= 1.0 else 0b010, mon) for tk in t]
    confirmed_at = t[np.array(got) != 0]
    assert confirmed_at[0] == pytest.approx(1.0 + wind.WIND_HELD_CONFIRM_S, abs=0.04)
    assert set(got) == {0, 0b001}
    assert monitor._confirmed(0, 3.0, 0, mon) == 0 and monitor._confirmed(0, 3.1, 0b001, mon) == 0


def test_a_verdict_begun_before_a_pause_in_judging_holds_again_after_it_before_it_counts():
    """Judging pauses (the phase ending, then not) without new windows: what the verdict held before
    says nothing of after, so it must hold ``WIND_HELD_CONFIRM_S`` again once judged again."""
    mon = WindEkf(LAYOUT)._monitor.arrays
    assert [monitor._confirmed(0, tk, 0b001, mon) for tk in (0.0, 0.4, 0.8)] == [0, 0, 0]
    resumed = 0.8 + monitor.VERDICT_PAUSE_S + 0.4
    assert monitor._confirmed(0, resumed, 0b001, mon) == 0
    t = resumed + np.arange(0.4, 2.0, 0.4)
    got = [monitor._confirmed(0, tk, 0b001, mon) for tk in t]
    assert any(got), got
    assert t[np.array(got) != 0][0] == pytest.approx(resumed + wind.WIND_HELD_CONFIRM_S, abs=0.4)
    # Readings 1 s apart (a 1 Hz pitot), one of them lost, are no pause.
    mon = WindEkf(LAYOUT)._monitor.arrays
    assert [monitor._confirmed(0, tk, 0b001, mon) for tk in (0.0, 1.0, 3.05)] == [0, 0b001, 0b001]


def test_held_readings_are_the_readings_less_the_imu_prediction_and_restart_with_the_windows():
    state = monitor.MonitorState(3, 50)
    mon = state.arrays
    cols = np.arange(3)
    valid = np.ones(3, dtype=np.bool_)
    mon[8][:, 1] = 0.1
    monitor._held_track(0, 0.0, cols, 3, np.zeros(3), valid, 0.0, mon)
    assert np.isnan(mon[36][0, monitor.H_NOW])  # the wind model: nothing noted, nothing kept
    monitor.note_corrections(mon, np.array([0.0, np.nan, np.nan]))
    assert mon[37][1, monitor.HV_NOTED] == 0.0  # the airspeed only
    # The model follows the probes (+0.1 m/s a second of corrections) while the IMU predicts a
    # steady speed of 50 m/s: probes 1 and 2 drift with the model, probe 3 stays at 50.
    for k in range(81):
        t = 0.1 * k
        chain = mon[37][0, monitor.HV_CHAIN]
        pred = 50.0 + chain
        z = np.array([50.0 + 0.1 * t, 50.0 + 0.1 * t, 50.0])
        monitor._held_track(0, t, cols, 3, z, valid, pred, mon)
        monitor.note_corrections(mon, np.array([0.01, 0.0, 0.0]))
    assert mon[37][0, monitor.HV_CLOSED] == 8
    monitor._held_dispute(0, 0.0, cols, 3, mon)
    # Held readings: probes 1 and 2 0.1 t m/s, probe 3 0. The reference: the oldest of the 6
    # buckets kept (t 2-3 s), its mean 2.45 s in.
    np.testing.assert_allclose(mon[36][:, monitor.H_REF], [0.245, 0.245, 0.0], atol=1e-9)
    assert abs(mon[36][2, monitor.H_NOW]) < 1e-9
    assert mon[36][0, monitor.H_NOW] > 0.7
    monitor.restart_windows(mon, state_prm(), 9.0)
    assert mon[37][0, monitor.HV_CHAIN] == 0.0 and mon[37][0, monitor.HV_CLOSED] == 0.0
    assert np.isnan(mon[36][:, monitor.H_NOW]).all() and np.isnan(mon[36][:, monitor.H_REF]).all()


def state_prm():
    """The monitor's per-probe parameters as far as restart_windows reads them (window, window_cfg,
    window_s)."""
    prm = [None] * 11
    prm[1] = np.full(3, 50, dtype=np.int64)
    prm[9] = np.full(3, 50, dtype=np.int64)
    prm[10] = np.zeros(3)
    return tuple(prm)


@pytest.mark.parametrize(("aircraft", "seed"), [("B747", 14), ("c172p", 25)])
def test_an_oscillating_vane_pair_in_turbulence_is_isolated_not_the_healthy_vane(cache, aircraft, seed):
    """Real JSBSim flights in moderate turbulence with every world mismatch, two vanes oscillating
    in phase (Table 1-1): the model followed the pair and the healthy vane's MSE rose first (B747
    seed 14 isolated it with one of the pair; c172p seed 25 found nothing). Alpha now coasts on the
    IMU and the lift relation while every vane is in a dispute (COAST_S)."""
    faulty, isolated = faulty_and_isolated(cache, aircraft, "world-turb-moderate-table1-1", seed, "alpha")
    assert len(faulty) == 2
    assert isolated == faulty


def coast_arguments(since_s=0.0, now_s=1.0, n_v=3, n_healthy=3, witnessed=0b010, q_gain=1e3, mismatch=False):
    """``_coasts``'s arguments for alpha (variable 1), every vane in a dispute since ``since_s``."""
    mon = monitor.MonitorState(3, 50).arrays
    mon[37][1, monitor.HV_DISPUTE] = 1.0
    mon[37][1, monitor.HV_SINCE] = since_s
    mon[21][:] = q_gain
    mon[16][1] = mismatch
    return 1, now_s, n_v, n_healthy, witnessed, mon


def test_alpha_coasts_only_early_in_a_dispute_of_three_vanes_in_moving_air_with_its_lift():
    assert monitor._coasts(*coast_arguments())
    assert monitor._coasts(*coast_arguments(now_s=monitor.COAST_S))
    assert not monitor._coasts(*coast_arguments(now_s=monitor.COAST_S + 0.1))  # too long: drifts
    assert monitor._coasts(*coast_arguments(n_healthy=2))  # the pair's survivor against the third
    assert not monitor._coasts(*coast_arguments(n_healthy=1))  # no dispute left
    assert not monitor._coasts(*coast_arguments(n_v=2, n_healthy=2))  # a pair: no third
    assert not monitor._coasts(*coast_arguments(witnessed=0b000))  # no lift relation
    assert not monitor._coasts(*coast_arguments(witnessed=0b100))  # beta's, not alpha's
    assert not monitor._coasts(*coast_arguments(q_gain=monitor.CALM_Q_GAIN))  # calm air
    assert not monitor._coasts(*coast_arguments(mismatch=True))
    args = list(coast_arguments())
    args[-1][37][1, monitor.HV_DISPUTE] = 0.0  # the dispute is over
    assert not monitor._coasts(*args)


def lone_state(lone_buckets, lone_now, others_buckets=(0.0,) * 6, others_now=0.0, noise_sigma=0.1, closed=6):
    """Three pitots in a dispute of all (probe 1 against the agreeing pair 2, 3), each with
    HELD_BUCKETS closed buckets of held readings (oldest first) and its smoothed one now, read at
    2.5 Hz, ``closed`` buckets closed so far (the ring turned over as ``_held_track`` turns it);
    returns the arguments of ``_dispute_waits`` less the time, ``all_read`` and ``undecided``."""
    args = held_state([0.0, 0.0, 0.0], noise_sigma=noise_sigma, interval_s=0.4)
    mon = args[-1]
    assert len(lone_buckets) == len(others_buckets) == monitor.HELD_BUCKETS
    mon[37][0, monitor.HV_CLOSED] = closed  # the oldest bucket in slot closed % HELD_BUCKETS
    mon[36][0, : monitor.HELD_BUCKETS] = np.roll(lone_buckets, closed)
    mon[36][1:, : monitor.HELD_BUCKETS] = np.roll(others_buckets, closed)
    mon[36][0, monitor.H_NOW] = lone_now
    mon[36][1:, monitor.H_NOW] = others_now
    mon[37][0, monitor.HV_TURNED] = 1.0
    return [args[0], args[1], args[2], args[4], args[3], args[5], args[6], args[7], args[8], mon]


def waits(state, tk=100.0, all_read=True, undecided=False):
    v, cols, n_v, isolated, valid, pair_n, pair_dis, window, noise_var, mon = state
    return monitor._dispute_waits(
        v, tk, cols, n_v, isolated, valid, all_read, undecided, pair_n, pair_dis, window, noise_var, mon
    )


RAMP = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)  # m/s: 0.1 m/s a second, the pair's held readings still


def test_a_lone_pitot_that_parted_slowly_in_a_turn_is_told_apart_from_a_jump_and_from_noise():
    """Its held reading less the others' (free of the wind's error, which they share) moved 0.6 m/s
    over 6 s, beyond 3 sigma of its noise in a movement (0.31 m/s at 0.1 m/s and 2.5 Hz), 0.2 of
    it in the last 2 s: it parted slowly. The same 0.6 m/s within the last bucket is a jump (a
    bias); 0.2 m/s in all is within the noise; every probe moving alike is the model's error. A
    jump already 1.5-2.5 s old reads as parted slowly: the MSEs find a bias at once, before it
    is (a 1 % bias in noise they find later may wait)."""
    v, cols, n_v, isolated, valid, pair_n, pair_dis, window, noise_var, mon = lone_state(RAMP, 0.6)
    slowly = monitor._parted_slowly
    assert v == 0 and noise_var[0] > 0.0 and mon[37][0, monitor.HV_TURNED] == 1.0

    def parted(state):
        return slowly(state[0], 0, state[1], state[2], state[3], state[4], state[8], state[9])

    assert parted(lone_state(RAMP, 0.6))
    assert parted(lone_state(RAMP, 0.6, closed=9))  # the ring turned over
    assert not parted(lone_state(RAMP[::-1], 0.6, closed=9))  # the same buckets, out of order
    assert not parted(lone_state((0.0,) * 5 + (0.6,), 0.6))  # a jump
    assert not parted(lone_state((0.0,) * 5 + (0.6,), 0.6, closed=11))
    assert parted(lone_state((0.0,) * 4 + (0.6,) * 2, 0.6))  # a jump 1.5-2.5 s old
    assert not parted(lone_state(tuple(b / 3 for b in RAMP), 0.2))  # within the noise
    assert not parted(lone_state(RAMP, 0.6, others_buckets=RAMP, others_now=0.6))  # all alike
    assert not parted(lone_state(RAMP, 0.6, noise_sigma=0.3))  # 0.6 m/s is in a noisier pitot's
    state = lone_state(RAMP, 0.6)
    state[-1][37][0, monitor.HV_CLOSED] = monitor.HELD_BUCKETS - 1
    assert not parted(state)  # not 6 s of held readings yet
    # Alone: against two that agree with each other; not a probe of the agreeing pair, nor one of a
    # noisy pair, which disagree with each other too.
    assert monitor._alone(0, cols, n_v, isolated, valid, pair_n, pair_dis, window)
    assert not monitor._alone(1, cols, n_v, isolated, valid, pair_n, pair_dis, window)
    pair_dis[1, 2] = 5.0
    assert not monitor._alone(0, cols, n_v, isolated, valid, pair_n, pair_dis, window)


def test_a_dispute_waits_in_a_turn_for_at_most_lone_wait_max_s():
    """Where the held wind cannot judge (the airflow turned) and a lone pitot parted slowly, no
    pitot of the dispute goes on its MSE, from the first step of the wait for LONE_WAIT_MAX_S; a
    new wait only once the dispute has ended (which clears the wait's start). A step that reads
    only some pitots goes on with a wait under way. Not in straight flight (the held verdict judges
    there), nor for a jump."""
    state = lone_state(RAMP, 0.6)
    assert waits(state, 100.0) and waits(state, 100.0 + monitor.LONE_WAIT_MAX_S)
    assert not waits(state, 100.1 + monitor.LONE_WAIT_MAX_S)
    assert not waits(state, 200.0)  # the same dispute: it has waited
    state[-1][37][0, monitor.HV_WAIT_START] = np.nan  # (what the dispute's end does)
    assert waits(state, 200.0)
    state[-1][36][0, monitor.H_NOW] = np.nan  # the lone pitot not read this step: no history now
    assert waits(state, 201.0, all_read=False)
    assert not waits(state, 201.0)
    straight = lone_state(RAMP, 0.6)
    straight[-1][37][0, monitor.HV_TURNED] = 0.0
    assert not waits(straight)
    assert not waits(lone_state((0.0,) * 5 + (0.6,), 0.6))


def calm_state(lone_buckets, lone_now):
    """:func:`lone_state` in straight flight: the held prediction to be trusted."""
    state = lone_state(lone_buckets, lone_now)
    state[-1][37][0, monitor.HV_TURNED] = 0.0
    return state


def test_in_calm_air_a_dispute_waits_for_the_imu_verdict_at_any_pace():
    """Where the held prediction judges (straight, calm) but has named nobody yet, a probe odd one
    out of others that agree with each other, parted from them beyond its noise, waits for the
    verdict: a jump as well (the verdict judges one at once), at most LONE_WAIT_MAX_S. Odd one
    out: it disagrees with one of two others or more, and those do not disagree with each other
    (a quiet pair apart, a noisier third between them: each of the pair is). No wait where it
    parted within its noise (0.3 m/s at 0.1 m/s and 2.5 Hz) or the others disagree."""
    calm = calm_state
    jump = calm((0.0,) * 6, 0.6)
    assert not waits(jump)  # the verdict not asked for: it judges, or nothing does
    assert waits(jump, 100.0, undecided=True) and not waits(
        jump, 100.1 + monitor.LONE_WAIT_MAX_S, undecided=True
    )
    assert waits(calm(RAMP, 0.6), undecided=True)
    assert not waits(calm((0.0,) * 6, 0.2), undecided=True)

    odd, alone = monitor._odd_one_out, monitor._alone
    between = calm((0.0,) * 6, 0.6)  # probe 1 apart from probe 2 only, probe 3 agrees with both
    v, cols, n_v, isolated, valid, pair_n, pair_dis, window, noise_var, mon = between
    pair_dis[0, 2] = 0.0
    assert odd(0, cols, n_v, isolated, valid, pair_n, pair_dis, window)
    assert not alone(0, cols, n_v, isolated, valid, pair_n, pair_dis, window)
    assert odd(1, cols, n_v, isolated, valid, pair_n, pair_dis, window)
    assert not odd(2, cols, n_v, isolated, valid, pair_n, pair_dis, window)
    assert waits(between, undecided=True)
    quarrel = calm((0.0,) * 6, 0.6)
    quarrel[6][1, 2] = 5.0  # the others disagree with each other: nobody is odd one out
    assert not waits(quarrel, undecided=True)
    assert not any(odd(j, cols, n_v, isolated, valid, pair_n, quarrel[6], window) for j in range(3))
    isolated[2] = True  # one other left: no majority to be odd against
    assert not odd(0, cols, n_v, isolated, valid, pair_n, pair_dis, window)

    # In a turn the wind's rule as before: a probe alone against every other, parted slowly.
    in_turn = lone_state((0.0,) * 6, 0.6)
    in_turn[6][0, 2] = 0.0
    assert not waits(in_turn, undecided=True)  # odd one out, but not alone
    assert not waits(lone_state((0.0,) * 5 + (0.6,), 0.6), undecided=True)  # a jump
    assert waits(lone_state(RAMP, 0.6), undecided=True)


def test_an_undecided_wait_needs_every_probe_read_to_have_its_reference():
    """Within HELD_BUCKETS s of a restart a dispute has no reference and no verdict can come: it does
    not wait for one."""
    state = calm_state((0.0,) * 6, 0.6)
    mon = state[-1]
    mon[36][2, monitor.H_REF] = np.nan
    assert not waits(state, undecided=True)
    mon[36][2, monitor.H_REF] = 0.0
    assert waits(state, undecided=True)


def test_the_five_state_model_asks_its_airspeed_judged_in_a_dispute_of_some_probes_the_wind_model_not():
    """The models' monitors: the five-state model's airspeed, whose held prediction is the IMU's own,
    judged in a dispute of some probes too (HV_SOME); the held wind, which a turn or a GPS lag
    moves, only in one of all. (That the five-state flights of seeds 28 and 45 are right because
    of it: the drift-pair test above.)"""
    from adsmon.core.engine import FdiEngine

    five = FdiEngine(ProbeLayout((3, 3, 3)))._monitor.arrays[37][:, monitor.HV_SOME]
    assert list(five) == [1.0, 0.0, 0.0]
    assert WindEkf(LAYOUT)._monitor.arrays[37][0, monitor.HV_SOME] == 0.0
