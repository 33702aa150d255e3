"""The adaptive EKF against synthetic truth: consistency, the paper's Fig. 3, re-admission, robustness."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adsmon.core.baselines import MedianVoter
from adsmon.core.config import EngineConfig
from adsmon.core.engine import FdiEngine, PlainEkf
from adsmon.core.types import ProbeLayout, StepBatch
from adsmon.synthetic import SensorNoise, coordinated_turn, flight_batch, pitch_manoeuvre

LAYOUT = ProbeLayout((3, 3, 3))


def kinds(events, kind):
    return [(e.variable, e.probe) for e in events if e.kind == kind]


def alarms(events):
    """Every event but the start of the monitored phase."""
    return [e for e in events if e.kind != "monitoring_started"]


def runaway(t, t_start, rate, hold):
    """Ramp from 0 at t_start with `rate` (SI/s) up to `hold`, then constant."""
    return np.clip((t - t_start) * rate, 0.0, hold)


def test_noise_free_run_has_vanishing_innovations():
    quiet = SensorNoise(accel=0, gyro=0, tas=0, angle=0, attitude=0)
    batch, x_true = flight_batch(pitch_manoeuvre(), 60.0, noise=quiet)
    # The kinematics alone (the synthetic flight's accelerations follow no lift curve).
    out = FdiEngine(LAYOUT, EngineConfig(lift_alpha=False)).run(batch)
    assert not alarms(out.events)
    # Only the discretisation error is left: under 1/1000 of the probes' noise sigma.
    assert np.nanmax(np.abs(out.innovation[:, :3])) < 1e-3 * 0.1  # m/s
    assert np.nanmax(np.abs(out.innovation[:, 3:])) < 1e-3 * np.radians(0.1)  # rad
    assert np.nanmax(np.abs(out.state - x_true)) < 1e-4
    # The lift relation's alpha is a measurement with its own error: it moves the estimate by
    # what its identified variance allows, a small share of the vanes' noise.
    with_lift = FdiEngine(LAYOUT).run(batch)
    assert not alarms(with_lift.events)
    assert np.nanmax(np.abs(with_lift.innovation[:, 3:])) < 0.2 * np.radians(0.1)
    assert np.nanmax(np.abs(with_lift.innovation[:, :3])) < 1e-2 * 0.1


@pytest.mark.parametrize("manoeuvre", [pitch_manoeuvre(), coordinated_turn()], ids=["pitch", "turn"])
def test_fault_free_mse_matches_theoretical_innovation_variance(manoeuvre):
    batch, x_true = flight_batch(manoeuvre, 120.0, seed=3)
    cfg = EngineConfig()
    out = FdiEngine(LAYOUT, cfg).run(batch)
    assert not kinds(out.events, "isolated")
    settled = slice(1000, None)
    theoretical = out.threshold[settled] / cfg.tas.threshold_multiple  # = diag(V_e) (eq. 26)
    ratio = np.nanmean(out.mse[settled], axis=0) / np.nanmean(theoretical, axis=0)
    assert np.all(np.abs(ratio - 1) < 0.2), ratio
    # The estimate is better than any single probe.
    err = np.abs(out.state[settled, :3] - x_true[settled, :3]).mean(axis=0)
    assert np.all(err < np.array([0.1, np.radians(0.1), np.radians(0.1)]) * 0.8)


def fig3_batch(seed=7):
    """Double runaway on alpha probes 1 and 2 (the same fault value), as in the paper's Fig. 3."""
    batch, x_true = flight_batch(pitch_manoeuvre(), 60.0, seed=seed)
    fault = runaway(batch.t, 20.0, np.radians(3.0), np.radians(6.0))
    for probe in (1, 2):
        batch.probes[:, LAYOUT.column("alpha", probe)] += fault
    return batch, x_true, fault


def test_fig3_plain_ekf_lies_between_the_probes():
    batch, x_true, fault = fig3_batch()
    out = PlainEkf(LAYOUT).run(batch)
    after = batch.t > 25.0
    offset = (out.state[after, 1] - x_true[after, 1]) / fault[after]
    assert 0.4 < offset.mean() < 0.9  # pulled about 2/3 of the way to the faulty pair
    assert not alarms(out.events)


def test_fig3_adaptive_ekf_isolates_the_faulty_pair_and_follows_probe_3():
    batch, x_true, _ = fig3_batch()
    out = FdiEngine(LAYOUT).run(batch)
    assert sorted(kinds(out.events, "isolated")) == [("alpha", 1), ("alpha", 2)]
    first = min(e.t for e in out.events if e.kind == "isolated")
    assert 20.0 < first < 21.0
    after = batch.t > 22.0
    assert np.max(np.abs(out.state[after, 1] - x_true[after, 1])) < np.radians(0.1)
    col3 = LAYOUT.column("alpha", 3)
    np.testing.assert_allclose(out.weight[after, col3][batch.probes_fresh[after, col3]], 1.0, rtol=1e-12)


def test_fig3_median_voter_follows_the_faulty_pair():
    batch, x_true, fault = fig3_batch()
    out = MedianVoter(LAYOUT).run(batch)
    assert kinds(out.events, "isolated") == [("alpha", 3)]  # the healthy probe is voted out
    after = batch.t > 25.0
    np.testing.assert_allclose(out.state[after, 1] - x_true[after, 1], fault[after], atol=np.radians(0.5))


def test_a_fault_that_ends_is_readmitted_within_hold_plus_one_window():
    cfg = EngineConfig()
    batch, _ = flight_batch(pitch_manoeuvre(), 60.0, seed=11)
    col = LAYOUT.column("tas", 2)
    on = (batch.t >= 20.0) & (batch.t < 30.0)
    batch.probes[on, col] += 3.0  # a 3 m/s bias for 10 s
    out = FdiEngine(LAYOUT, cfg).run(batch)
    isolated = [e for e in out.events if e.kind == "isolated"]
    readmitted = [e for e in out.events if e.kind == "readmitted"]
    assert [(e.variable, e.probe) for e in isolated] == [("tas", 2)]
    assert [(e.variable, e.probe) for e in readmitted] == [("tas", 2)]
    assert 20.0 <= isolated[0].t < 20.5
    window_s = cfg.tas.window / 100.0
    assert 30.0 < readmitted[0].t <= 30.0 + cfg.tas.readmit_hold_s + window_s + 0.02
    assert readmitted[0].mse < cfg.tas.hysteresis * readmitted[0].threshold


@pytest.mark.parametrize("method", [FdiEngine, MedianVoter], ids=["adaptive", "voter"])
def test_a_silent_probe_is_isolated_and_readmitted_when_it_reports_again(method):
    batch, _ = flight_batch(pitch_manoeuvre(), 60.0, seed=12)
    col = LAYOUT.column("alpha", 3)
    batch.probes_fresh[(batch.t >= 20.0) & (batch.t < 30.0), col] = False  # a 10 s dropout
    out = method(LAYOUT).run(batch)
    isolated = [e for e in out.events if e.kind == "isolated"]
    readmitted = [e for e in out.events if e.kind == "readmitted"]
    assert [(e.variable, e.probe) for e in isolated] == [("alpha", 3)]
    assert 20.9 < isolated[0].t < 21.2  # silent_after_s = 1 s after the last reading
    assert [(e.variable, e.probe) for e in readmitted] == [("alpha", 3)]
    assert 30.0 < readmitted[0].t < 36.0
    if method is FdiEngine:
        assert isolated[0].detail == "silent"
        assert out.isolated[(batch.t > 22) & (batch.t < 30), col].all()


def test_a_slow_probe_is_silent_only_after_five_of_its_intervals():
    batch, _ = flight_batch(pitch_manoeuvre(), 40.0, seed=14)
    col = LAYOUT.column("tas", 3)
    slow = np.zeros(len(batch), dtype=bool)
    slow[::100] = True  # 1 Hz (the others at the IMU rate)
    batch.probes_fresh[:, col] &= slow
    batch.probes_fresh[batch.t >= 25.0, col] = False  # and then it stops
    out = FdiEngine(LAYOUT).run(batch)
    isolated = [e for e in out.events if e.kind == "isolated"]
    assert [(e.variable, e.probe) for e in isolated] == [("tas", 3)]
    assert isolated[0].detail == "silent" and 28.9 < isolated[0].t < 29.2  # last reading at 24.01 s


def test_every_probe_silent_loses_the_variable():
    batch, _ = flight_batch(pitch_manoeuvre(), 30.0, seed=13)
    for probe in (1, 2, 3):
        batch.probes_fresh[batch.t >= 20.0, LAYOUT.column("tas", probe)] = False
    out = FdiEngine(LAYOUT).run(batch)
    assert [e.variable for e in out.events if e.kind == "variable_lost"] == ["tas"]
    assert sorted(kinds(out.events, "isolated")) == [("tas", 1), ("tas", 2), ("tas", 3)]


def test_every_probe_out_loses_and_restores_the_variable():
    batch, x_true = flight_batch(pitch_manoeuvre(), 60.0, seed=5)
    on = (batch.t >= 20.0) & (batch.t < 25.0)
    for probe in (1, 2, 3):
        batch.probes[on, LAYOUT.column("beta", probe)] += np.radians(3.0) * probe
    out = FdiEngine(LAYOUT).run(batch)
    lost = [e for e in out.events if e.kind == "variable_lost"]
    restored = [e for e in out.events if e.kind == "variable_restored"]
    assert [e.variable for e in lost] == ["beta"] and [e.variable for e in restored] == ["beta"]
    assert lost[0].t < restored[0].t
    coasting = (batch.t > lost[0].t) & (batch.t < 25.0)
    # Coasting on the kinematics: the estimate stays near the truth, not the faulty probes.
    assert np.max(np.abs(out.state[coasting, 2] - x_true[coasting, 2])) < np.radians(0.5)


@pytest.mark.parametrize("counts", [(1, 1, 1), (2, 4, 0), (5, 3, 2), (1, 0, 0)])
def test_any_number_of_probes(counts):
    layout = ProbeLayout(counts)
    batch, x_true = flight_batch(pitch_manoeuvre(), 30.0, layout=layout, seed=2)
    out = FdiEngine(layout).run(batch)
    assert out.mse.shape == (len(batch), layout.n_probes)
    assert not kinds(out.events, "isolated")
    assert np.abs(out.state[500:, 0] - x_true[500:, 0]).mean() < 0.1


def test_non_finite_inputs_are_rejected_and_counted_not_propagated():
    batch, _ = flight_batch(pitch_manoeuvre(), 20.0, seed=1)
    batch.imu[500, 2] = np.nan
    batch.imu[510, 4] = np.inf
    batch.probes[520, 0] = np.nan
    batch.attitude[1800, 1] = -np.inf
    engine = FdiEngine(LAYOUT)
    out = engine.run(batch)
    started = [e.t for e in out.events if e.kind == "monitoring_started"]
    assert started == [pytest.approx(1.0)]  # airborne, after the phase's 1 s hold
    assert np.all(np.isfinite(out.state[batch.t >= started[0]]))
    c = engine.counts
    assert (c["rejected_imu"], c["rejected_air"], c["rejected_attitude"]) == (2, 1, 1)
    assert c["air_used"] + c["air_not_monitored"] == len(batch) * LAYOUT.n_probes - 1
    assert len([e for e in out.events if e.kind == "rejected_input"]) == 2  # at most one a second


def test_time_jump_back_and_gap_are_data_gap_events_and_the_filter_recovers():
    batch, x_true = flight_batch(pitch_manoeuvre(), 40.0, seed=1)
    t = batch.t.copy()
    t[1500:] += 2.0  # a 2 s gap
    t[3000:] -= 5.0  # a jump back
    batch = dataclasses.replace(batch, t=t)
    out = FdiEngine(LAYOUT).run(batch)
    gaps = [e.t for e in out.events if e.kind == "data_gap"]
    assert gaps == [pytest.approx(t[1500]), pytest.approx(t[3000])]
    assert not kinds(out.events, "isolated")
    assert np.abs(out.state[-500:, 0] - x_true[-500:, 0]).mean() < 0.1


def test_broken_covariance_triggers_a_filter_reset():
    batch, x_true = flight_batch(pitch_manoeuvre(), 10.0, seed=1)
    engine = FdiEngine(LAYOUT)
    engine.run(batch.slice(0, 300))
    engine.P[:] = np.nan
    out = engine.run(batch.slice(300, len(batch)))
    assert [e.kind for e in out.events] == ["filter_reset"]
    assert engine.counts["filter_resets"] == 1
    assert np.all(np.isfinite(out.state)) and np.all(np.linalg.eigvalsh(engine.P) > 0)
    assert abs(out.state[-1, 0] - x_true[-1, 0]) < 0.2


def test_indefinite_covariance_with_a_positive_diagonal_is_reset_within_the_full_test_period():
    """The diagonal and 2x2 minors are checked every step, the full Cholesky test every
    CHOLESKY_EVERY steps, counted in the state (a run in chunks tests the same steps)."""
    from adsmon.core.kernel import CHOLESKY_EVERY

    batch, _ = flight_batch(pitch_manoeuvre(), 10.0, seed=1)
    block = np.array([[1.0, 0.9, -0.9], [0.9, 1.0, 0.9], [-0.9, 0.9, 1.0]])
    assert np.linalg.eigvalsh(block).min() < 0  # indefinite, yet every 2x2 minor is positive
    resets = []
    for chunk in (None, 3):
        engine = FdiEngine(LAYOUT)
        engine.run(batch.slice(0, 303))
        d = np.sqrt(np.diag(engine.P)[:3])
        engine.P[:3, :3] = block * np.outer(d, d)
        engine.P[:3, 3:] = 0.0
        engine.P[3:, :3] = 0.0
        rest = batch.slice(303, len(batch))
        if chunk is None:
            events = engine.run(rest).events
        else:
            runs = [engine.run(rest.slice(i, i + chunk)) for i in range(0, len(rest), chunk)]
            events = [e for run in runs for e in run.events]
        reset = [e.t for e in events if e.kind == "filter_reset"]
        assert len(reset) == 1
        resets.append(reset[0])
    assert resets[0] == resets[1]
    assert resets[0] <= batch.t[303 + CHOLESKY_EVERY]


def test_chunked_runs_equal_one_run():
    batch, _, _ = fig3_batch()
    whole = FdiEngine(LAYOUT).run(batch)
    engine = FdiEngine(LAYOUT)
    parts = [engine.run(batch.slice(a, min(a + 777, len(batch)))) for a in range(0, len(batch), 777)]
    np.testing.assert_array_equal(np.concatenate([p.state for p in parts]), whole.state)
    assert [e.as_dict() for p in parts for e in p.events] == [e.as_dict() for e in whole.events]


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(0.5, 30.0),
    st.floats(0.001, 0.1),
)
def test_covariance_stays_symmetric_positive_definite(seed, accel_scale, dt):
    """Random, rough input sequences (large specific forces and rates, random steps)."""
    rng = np.random.default_rng(seed)
    n = 60
    t = np.cumsum(rng.uniform(0.2, 1.0, n) * dt)
    imu = np.concatenate(
        [rng.normal(0, accel_scale, (n, 3)) + [0, 0, -9.8], rng.normal(0, 1.0, (n, 3))], axis=1
    )
    att = rng.uniform(-1.2, 1.2, (n, 2))
    probes = np.concatenate([rng.uniform(2, 250, (n, 3)), rng.uniform(-0.5, 0.5, (n, 6))], axis=1)
    fresh = rng.random((n, 9)) < 0.7
    batch = StepBatch(t, imu, att, rng.random(n) < 0.5, probes, fresh, np.full(n, 9.81))
    engine = FdiEngine(LAYOUT)
    for k in range(n):
        engine.run(batch.slice(k, k + 1))
        P = engine.P
        np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-12 * np.abs(P).max())
        assert np.all(np.linalg.eigvalsh(P) > 0)
        assert np.all(np.isfinite(engine.x))


def _first_isolation_delay(config: EngineConfig, batch: StepBatch, onset_s: float) -> float:
    """Seconds from ``onset_s`` to the isolation of the first airspeed probe, the only one isolated."""
    out = FdiEngine(ProbeLayout((3, 3, 3)), config).run(batch)
    isolated = [e for e in out.events if e.kind == "isolated"]
    assert isolated and all(e.variable == "tas" and e.probe == 1 for e in isolated), isolated
    assert isolated[0].t >= onset_s
    return isolated[0].t - onset_s


def test_windows_last_seconds_at_telemetry_rates():
    """A 50-sample window lasts 20 s at 2.5 Hz telemetry: fitted to ``window_s`` (10 s: 25 samples)
    a bias of four sigma on one of three pitots is isolated within seconds, sooner than with the
    window in samples, and only that probe."""
    batch, _ = flight_batch(pitch_manoeuvre(), 90.0, layout=ProbeLayout((3, 3, 3)), seed=4)
    fresh = np.zeros_like(batch.probes_fresh)
    fresh[::40] = True  # 2.5 Hz air data at the 100 Hz IMU
    config = EngineConfig()
    onset_s = 60.0
    probes = batch.probes.copy()
    probes[batch.t >= onset_s, 0] += 4.0 * config.tas.sigma
    slow = dataclasses.replace(batch, probes=probes, probes_fresh=fresh)
    fitted = _first_isolation_delay(config, slow, onset_s)
    in_samples = dataclasses.replace(config, tas=dataclasses.replace(config.tas, window_s=0.0))
    unfitted = _first_isolation_delay(in_samples, slow, onset_s)
    print(f"isolated {fitted:.2f} s after the onset with the window fitted, {unfitted:.2f} s without")
    assert fitted <= 5.0
    assert fitted < unfitted
