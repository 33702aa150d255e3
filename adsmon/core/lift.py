"""The lift and side-force relations: alpha and beta from the accelerometers, identified from the data
(issue 11).

A vertical gust changes alpha without an inertial acceleration, so the kinematic model cannot
predict it; but the lift it changes is what the accelerometers measure. Over a short stretch of
flight (speed, altitude, flaps and mass roughly constant) the lift coefficient is linear in alpha,
``-Az m = q_bar S (CL0 + CLa alpha)``, so

    alpha = a + b * n_z * (V_REF / V)^2,        n_z = -(Az - b_Az) / g,

with ``a`` and ``b`` the aircraft's own, found here by an exponentially weighted least-squares fit
of the consolidated alpha on ``n_z (V_REF / V)^2`` while the alpha probes agree (time constant
:data:`LIFT_TAU_S`). The fitted value is handed to the five-state model as one more measurement of
alpha, with the variance its own prediction errors have had while the probes agreed: gusts come to
the model through the accelerometers, not through the majority of the probes, so a pair of vanes
that do not follow the gusts (stuck, oscillating) no longer outvotes the one that does.

The same holds sideways: the side force is linear in beta, ``Ay m = q_bar S CYb beta``, so beta is
fitted on ``n_y (V_REF / V)^2``, ``n_y = (Ay - b_Ay) / g``, with a negative slope (CYb < 0). It is a
weaker relation (the rudder and yaw rate add side force; the fit's errors are larger), and its
variance says so: it matters where the vanes disagree by far more than that.

The slope is only trusted once the regressor has moved enough for its standard error to be below
:data:`LIFT_SLOPE_REL_ERROR` of its value (a manoeuvre or bumpy air); in steady calm flight the last
such slope is kept, and before any the relation is not used. It learns only while two or more
healthy vanes are read and agree (a layout with one vane gets no relation), and is not used while
its variable is in model mismatch. Not used on the ground (the wheels carry the weight) nor by the
plain EKF, the pitot-only and the cross-check models.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Speed that scales the load factor (m/s): keeps the slope of the same order for any aircraft.
V_REF_M_S = 100.0
#: Time constant of the weighted fit (s): speed, altitude and configuration change more slowly.
LIFT_TAU_S = 30.0
#: The slope is taken once its standard error is below this share of it.
LIFT_SLOPE_REL_ERROR = 0.1
#: Samples of agreement before the fit's own prediction errors are a variance.
LIFT_MIN_SAMPLES = 200
#: Weighted samples the fit needs before its slope is judged.
LIFT_MIN_WEIGHT = 50.0
#: The fit's prediction errors are not white (slow model errors); the measurement's variance is
#: this many times their mean square, so that the model does not average them away.
LIFT_R_FACTOR = 2.0

# State layout, shape (N_LIFT,).
L_W, L_X, L_Y, L_XX, L_XY, L_YY = 0, 1, 2, 3, 4, 5  # weighted sums: 1, x, y, x^2, x y, y^2
L_SLOPE, L_SLOPE_KNOWN = 6, 7
L_E2, L_E2_N = 8, 9  # mean square of the a-priori prediction errors, and their count
L_T = 10  # time of the last sample, s
N_LIFT = 11


#: The load factor of each relation is this sign times the specific force (-Az for alpha, Ay for beta).
LOAD_SIGN = (-1.0, 1.0)
#: The sign of each relation's slope (alpha up with the load factor, beta against the side force).
SLOPE_SIGN = (1.0, -1.0)


def new_state() -> np.ndarray:
    """Two fits that know nothing yet (alpha, beta), shape (2, N_LIFT)."""
    state = np.zeros((2, N_LIFT))
    state[:, L_T] = np.nan
    return state


@njit(cache=True, error_model="numpy")
def regressor(a_m_s2, bias_m_s2, tas_m_s, g_m_s2, v_min_m_s):
    """``n (V_REF / V)^2``: a load factor (``-Az`` for alpha, ``Ay`` for beta, minus its bias,
    in g) scaled by the dynamic pressure (1 / V^2)."""
    v = max(tas_m_s, v_min_m_s)
    return (a_m_s2 - bias_m_s2) / g_m_s2 * (V_REF_M_S / v) ** 2


@njit(cache=True, error_model="numpy")
def predict(state, t, x):
    """One fit's (``state``, shape (N_LIFT,)) alpha or beta (rad) at time ``t`` (s) and regressor
    ``x``, and its measurement variance (rad^2); NaN, NaN when the fit is not ready (no trusted slope
    yet, too few samples for its error) or has learnt nothing for :data:`LIFT_TAU_S` (after a gap, a
    new flight phase, a dispute: its means are stale)."""
    if state[L_SLOPE_KNOWN] == 0.0 or state[L_E2_N] < LIFT_MIN_SAMPLES or state[L_W] <= 0.0:
        return np.nan, np.nan
    if not t - state[L_T] <= LIFT_TAU_S:
        return np.nan, np.nan
    w = state[L_W]
    mean_x, mean_y = state[L_X] / w, state[L_Y] / w
    return mean_y + state[L_SLOPE] * (x - mean_x), LIFT_R_FACTOR * state[L_E2]


@njit(cache=True, error_model="numpy")
def learn(state, t, x, alpha_rad, sign):
    """Add one sample of agreeing probes: the consolidated ``alpha_rad`` (or beta) at regressor
    ``x``, time ``t``; ``sign`` the slope's expected sign (:data:`SLOPE_SIGN`).

    The a-priori error of the fit is counted first (so the variance is that of predictions, not
    of a fit to its own data), then the weighted sums forget by ``exp(-dt / LIFT_TAU_S)`` and take
    the sample, and the slope is refreshed if the regressor's spread makes it precise enough.
    """
    if state[L_SLOPE_KNOWN] != 0.0 and state[L_W] > 0.0:
        w = state[L_W]
        e = alpha_rad - (state[L_Y] / w + state[L_SLOPE] * (x - state[L_X] / w))
        n = state[L_E2_N] + 1.0
        a = max(1.0 / n, 1.0 / LIFT_MIN_SAMPLES)
        state[L_E2] += a * (e * e - state[L_E2])
        state[L_E2_N] = n
    last = state[L_T]
    keep = math.exp(-(t - last) / LIFT_TAU_S) if last == last and t >= last else 0.0
    for i in range(L_YY + 1):
        state[i] *= keep
    state[L_W] += 1.0
    state[L_X] += x
    state[L_Y] += alpha_rad
    state[L_XX] += x * x
    state[L_XY] += x * alpha_rad
    state[L_YY] += alpha_rad * alpha_rad
    state[L_T] = t
    w = state[L_W]
    if w < LIFT_MIN_WEIGHT:
        return
    sxx = state[L_XX] - state[L_X] * state[L_X] / w
    sxy = state[L_XY] - state[L_X] * state[L_Y] / w
    syy = state[L_YY] - state[L_Y] * state[L_Y] / w
    if not sxx > 0.0:
        return
    slope = sxy / sxx
    resid = max(syy - slope * sxy, 0.0) / max(w - 2.0, 1.0)
    se = math.sqrt(resid / sxx)
    if se < LIFT_SLOPE_REL_ERROR * abs(slope) and slope * sign > 0.0:
        state[L_SLOPE] = slope
        state[L_SLOPE_KNOWN] = 1.0
