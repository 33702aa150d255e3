"""The lift relation (adsmon.core.lift): alpha from the accelerometers, identified in flight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adsmon.core import lift
from adsmon.evaluate import _engine, given_value, simulated_run, world_campaign


def fitted(x, alpha, rate_hz=20.0):
    state = lift.new_state()[0]
    for i, (xi, ai) in enumerate(zip(x, alpha, strict=True)):
        lift.learn(state, i / rate_hz, xi, ai, 1.0)
    return state


def test_the_slope_and_the_prediction_error_are_learnt_from_moving_data():
    rng = np.random.default_rng(2)
    n = 2000
    x = 1.0 + 0.3 * rng.standard_normal(n)  # bumpy air: the load factor moves
    alpha = 0.02 + 0.05 * x + rng.normal(0.0, 0.001, n)
    state = fitted(x, alpha)
    assert state[lift.L_SLOPE_KNOWN] == 1.0
    assert state[lift.L_SLOPE] == pytest.approx(0.05, rel=0.02)
    value, variance = lift.predict(state, state[lift.L_T], 1.2)
    assert value == pytest.approx(0.02 + 0.05 * 1.2, abs=3e-4)
    # The variance is that of its a-priori errors (noise 0.001 rad), times the safety factor.
    assert variance == pytest.approx(lift.LIFT_R_FACTOR * 0.001**2, rel=0.3)


def test_no_slope_is_trusted_while_the_load_factor_does_not_move():
    rng = np.random.default_rng(3)
    n = 2000
    x = 1.0 + 1e-4 * rng.standard_normal(n)  # steady calm flight
    alpha = 0.05 + rng.normal(0.0, 0.001, n)
    state = fitted(x, alpha)
    assert state[lift.L_SLOPE_KNOWN] == 0.0
    assert all(math.isnan(v) for v in lift.predict(state, state[lift.L_T], 1.0))


def test_a_fit_that_has_learnt_nothing_for_its_time_constant_is_not_used():
    rng = np.random.default_rng(5)
    x = 1.0 + 0.3 * rng.standard_normal(2000)
    state = fitted(x, 0.02 + 0.05 * x + rng.normal(0.0, 0.001, len(x)))
    last = state[lift.L_T]
    assert np.isfinite(lift.predict(state, last + 0.5 * lift.LIFT_TAU_S, 1.0)[0])
    assert all(math.isnan(v) for v in lift.predict(state, last + 2.0 * lift.LIFT_TAU_S, 1.0))


def test_a_slope_once_known_is_kept_through_steady_flight():
    rng = np.random.default_rng(4)
    x = np.concatenate([1.0 + 0.3 * rng.standard_normal(1500), np.full(3000, 1.0)])
    alpha = 0.02 + 0.05 * x + rng.normal(0.0, 0.001, len(x))
    state = fitted(x, alpha)
    assert state[lift.L_SLOPE] == pytest.approx(0.05, rel=0.05)


@pytest.fixture(scope="module")
def cache(world_flights):
    return world_flights


@pytest.mark.parametrize("seed", [1, 2])
def test_in_turbulence_an_oscillating_pair_of_vanes_is_isolated_not_the_healthy_one(cache, seed):
    """A real JSBSim c172p flight in light turbulence (with every world mismatch), two of the three
    vanes oscillating (Table 1-1): the lift relation tells the model which vane follows the gusts."""
    campaign = world_campaign(cache_dir=cache)
    run = simulated_run(campaign, "c172p", "world-turb-light-table1-1", seed)
    faulty = {f["probe"] for f in run.manifest["faults"]}
    isolated = {
        e.probe
        for e in _engine("adaptive-ekf", run, campaign.config).run(run.batch).events
        if e.kind == "isolated" and e.variable == "alpha"
    }
    assert isolated == faulty


def speed_fit(rng, v_true_m_s=60.0, n=3000, load_noise=0.15):
    """A fit learnt in bumpy air at ``v_true_m_s``: alpha follows the true load factor, while the
    accelerometer's load factor carries unsteady lift the vanes do not see (``load_noise``)."""
    load = 1.0 + 0.3 * rng.standard_normal(n)
    alpha = -0.05 + 0.02 * load * (lift.V_REF_M_S / v_true_m_s) ** 2 + rng.normal(0.0, 0.0005, n)
    measured = load + load_noise * rng.standard_normal(n)
    return fitted(measured * (lift.V_REF_M_S / v_true_m_s) ** 2, alpha), alpha, measured


def test_the_witness_airspeed_is_the_model_error_the_lift_sees():
    """The model at 54 m/s where the air is flowing at 60 (every pitot reading 10 % low): the
    vanes' alpha and the load factor say 60, so the witness says -6 m/s; with the model right, 0."""
    rng = np.random.default_rng(6)
    state, _, _ = speed_fit(rng)
    t = state[lift.L_T]
    alpha_level = -0.05 + 0.02 * (lift.V_REF_M_S / 60.0) ** 2  # level flight, 1 g, at 60 m/s

    def witness(v_model):
        x = lift.regressor(9.81, 0.0, v_model, 9.81, 5.0)
        return lift.speed_error(state, t, x, alpha_level, v_model, 5.0)[0]

    assert witness(60.0) == pytest.approx(0.0, abs=0.3)
    assert witness(54.0) == pytest.approx(-6.0, abs=0.5)
    assert witness(66.0) == pytest.approx(6.0, abs=0.6)
    assert all(math.isnan(v) for v in lift.speed_error(lift.new_state()[0], t, 1.0, alpha_level, 60.0, 5.0))
    # As a measurement: the alpha fit's prediction errors (the load factor's unsteady part, about
    # 8 mrad) through d v / d alpha (0.7 m/s per mrad at 60 m/s here), times the safety factor.
    x = lift.regressor(9.81, 0.0, 60.0, 9.81, 5.0)
    variance = lift.speed_error(state, t, x, alpha_level, 60.0, 5.0)[1]
    assert 3.0 < math.sqrt(variance) < 10.0


def test_the_witness_does_not_stretch_a_true_change_of_speed_by_the_slopes_attenuation():
    """The aircraft slows from 60 to 50 m/s with the pitots right: alpha rises, and the witness
    stays near 0. The load factor's unsteady part flattens the fitted slope of alpha on it
    (attenuation); inverting that slope would have taken the rise of alpha for a larger change of
    speed than the one the pitots saw, and the witness would have moved by metres a second."""
    rng = np.random.default_rng(7)
    state, _, _ = speed_fit(rng, load_noise=0.3)
    t = state[lift.L_T]
    assert state[lift.L_SLOPE] < 0.7 * 0.02  # attenuated: the true slope is 0.02 rad per unit
    v = 50.0
    alpha_slow = -0.05 + 0.02 * (lift.V_REF_M_S / v) ** 2
    x = lift.regressor(9.81, 0.0, v, 9.81, 5.0)
    assert abs(lift.speed_error(state, t, x, alpha_slow, v, 5.0)[0]) < 0.5
    # What inverting the attenuated slope would have said: metres a second.
    w = state[lift.L_W]
    inverted = state[lift.L_X] / w + (alpha_slow - state[lift.L_Y] / w) / state[lift.L_SLOPE]
    assert v - v * math.sqrt(x / inverted) > 3.0


@pytest.mark.parametrize("seed", [3, 7])
def test_in_moderate_turbulence_a_runaway_of_every_pitot_is_isolated_as_common_mode(cache, seed):
    """A real JSBSim c172p flight in moderate turbulence (with every world mismatch), every pitot
    running away together at 1 m/s a second: no vote sees it, the corrections are lost in the
    gusts (and go to the accelerometer's bias state), but the vanes and the load factor keep
    saying the true airspeed, so the three pitots are isolated as common mode, within 20 s."""
    campaign = world_campaign(cache_dir=cache)
    run = simulated_run(campaign, "c172p", "world-turb-moderate-triple-pitot", seed)
    onset = min(f["t_start"] for f in run.manifest["faults"])
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    isolated = [e for e in out.events if e.kind == "isolated"]
    assert [(f["variable"], f["probe"]) for f in run.manifest["faults"]] == [("tas", "all")]
    assert len({e.probe for e in isolated}) == run.layout.counts[0] == 3
    assert all(e.variable == "tas" and e.detail == "common_mode" for e in isolated)
    assert max(e.t for e in isolated) - onset < 20.0
    # They stay out (the model that followed them would take them back at once), and the airspeed
    # given is the model's, restarted at the lift's airspeed and fed by it: nearer the truth than
    # the pitots it replaces by far, not their median (but for moments where the vanes disagree
    # and the witness has not been read for 2 s).
    assert not [e for e in out.events if e.kind == "readmitted"]
    after = run.batch.t > max(e.t for e in isolated) + 1.0
    assert out.median[after, 0].mean() < 0.1
    given = given_value(out, 0, campaign.config.settle_s)
    on_airspeed = run.layout.variable_index == 0
    fresh = after & run.batch.probes_fresh[:, on_airspeed].all(axis=1)
    median = np.median(run.batch.probes[:, on_airspeed], axis=1)
    truth = run.truth[:, 0]

    def rms(value):
        return float(np.sqrt(np.mean((value[fresh] - truth[fresh]) ** 2)))

    assert rms(given) < 0.5 * rms(median)
