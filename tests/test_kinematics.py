"""Equations 12-16: analytic Jacobians, the compiled copy, gravity, and consistency with truth."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adsmon.core import kernel
from adsmon.core.gravity import normal_gravity
from adsmon.core.kinematics import body_velocity_to_state, input_matrix, state_derivative, state_jacobian
from adsmon.synthetic import coordinated_turn, pitch_manoeuvre, truth

states = st.tuples(
    st.floats(5.0, 300.0),
    st.floats(-0.6, 0.6),
    st.floats(-0.5, 0.5),
    st.floats(-3.0, 3.0),
    st.floats(-1.3, 1.3),
).map(np.array)
inputs = st.tuples(*[st.floats(-30.0, 30.0)] * 3, *[st.floats(-2.0, 2.0)] * 3).map(np.array)


def numeric_jacobian(fun, x, h=1e-6):
    cols = []
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h * max(1.0, abs(x[i]))
        cols.append((fun(x + e) - fun(x - e)) / (2 * e[i]))
    return np.stack(cols, axis=1)


@settings(max_examples=300, deadline=None)
@given(states, inputs, st.floats(9.7, 9.85))
def test_state_jacobian_matches_finite_differences(x, u, g):
    analytic = state_jacobian(x, u, g)
    numeric = numeric_jacobian(lambda s: state_derivative(s, u, g), x)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-6)


@settings(max_examples=300, deadline=None)
@given(states, inputs)
def test_input_matrix_matches_finite_differences(x, u):
    numeric = numeric_jacobian(lambda v: state_derivative(x, v, 9.81), u)
    np.testing.assert_allclose(input_matrix(x), numeric, rtol=1e-6, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(states, inputs)
def test_compiled_kinematics_equal_numpy(x, u):
    out = np.empty(5)
    kernel._derivative(x, u, 9.8, 1.0, out)
    np.testing.assert_allclose(out, state_derivative(x, u, 9.8), rtol=1e-13, atol=1e-13)
    F, G = np.empty((5, 5)), np.empty((5, 6))
    kernel._jacobians(x, u, 9.8, 1.0, F, G)
    np.testing.assert_allclose(F, state_jacobian(x, u, 9.8), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(G, input_matrix(x), rtol=1e-13, atol=1e-13)


def test_no_division_by_zero_near_zero_airspeed_and_90_deg():
    x = np.array([0.0, 0.1, np.pi / 2, 0.1, np.pi / 2])
    u = np.array([0.0, 0.0, -9.8, 0.1, 0.1, 0.1])
    assert np.all(np.isfinite(state_derivative(x, u, 9.8)))
    assert np.all(np.isfinite(state_jacobian(x, u, 9.8)))


def test_level_flight_at_rest_is_an_equilibrium():
    g = 9.80665
    xdot = state_derivative(np.array([50.0, 0.0, 0.0, 0.0, 0.0]), np.array([0, 0, -g, 0, 0, 0]), g)
    np.testing.assert_allclose(xdot, 0.0, atol=1e-12)


def test_wgs84_normal_gravity_known_values():
    # Equator and pole at the ellipsoid: WGS-84 defining values.
    assert normal_gravity(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert normal_gravity(np.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)
    # 45 deg: 9.806199 m/s^2; an airliner at 11 km over the equator: about 9.7464.
    assert normal_gravity(np.radians(45.0), 0.0) == pytest.approx(9.806199, abs=1e-5)
    cruise = normal_gravity(0.0, 11000.0)
    assert cruise == pytest.approx(9.7464, abs=5e-4)
    assert 9.80665 - cruise > 0.05  # why a constant g is wrong


def test_body_velocity_to_state():
    x = body_velocity_to_state(np.array([100.0, 10.0, 5.0]))
    assert x[0] == pytest.approx(np.sqrt(100**2 + 10**2 + 5**2))
    assert x[1] == pytest.approx(np.arctan2(5.0, 100.0))
    assert x[2] == pytest.approx(np.arcsin(10.0 / x[0]))


@pytest.mark.parametrize("manoeuvre", [coordinated_turn(), pitch_manoeuvre()], ids=["turn", "pitch"])
def test_integrating_exact_inputs_reproduces_the_analytic_states(manoeuvre):
    """60 s of RK4 on eqs. 12-16 with the exact inputs tracks the analytic truth."""
    rate = 100.0
    t = np.arange(0, 60.0 + 1e-9, 1 / rate)
    x_true, u = truth(manoeuvre, t)
    x = x_true[0].copy()
    dt = 1 / rate
    worst = np.zeros(5)
    for k in range(1, len(t)):
        um = 0.5 * (u[k - 1] + u[k])
        k1 = state_derivative(x, u[k - 1], 9.80665)
        k2 = state_derivative(x + 0.5 * dt * k1, um, 9.80665)
        k3 = state_derivative(x + 0.5 * dt * k2, um, 9.80665)
        k4 = state_derivative(x + dt * k3, u[k], 9.80665)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        worst = np.maximum(worst, np.abs(x - x_true[k]))
    assert worst[0] < 1e-3  # m/s
    assert np.all(worst[1:] < 1e-5)  # rad
