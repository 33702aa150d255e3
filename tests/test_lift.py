"""The lift relation (adsmon.core.lift): alpha from the accelerometers, identified in flight."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adsmon.core import lift
from adsmon.evaluate import _engine, simulated_run, world_campaign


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
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("flights"))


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
