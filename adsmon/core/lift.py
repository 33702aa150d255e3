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

The alpha fit also gives an airspeed (:func:`speed_error`): the load factor and the vanes' alpha
say what ``(V_REF / V)^2`` is, whatever the pitots read. The common-mode test takes it as a
witness of the model's airspeed (:mod:`adsmon.core.monitor`): a runaway of every pitot moves the
model and not the lift; while no pitot is healthy, it is the airspeed the model takes (and the
fits do not learn: their regressors take a measured airspeed).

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
#: The airspeed witness (:func:`speed_error`) needs both regressors above this share of the fit's mean.
WITNESS_MIN_REGRESSOR = 0.3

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
def ready(state, t):
    """Whether a fit (``state``, shape (N_LIFT,)) can be used at time ``t`` (s): it has a trusted
    slope, enough samples for its error, and has learnt within :data:`LIFT_TAU_S` (after a gap, a
    new flight phase, a dispute its means are stale)."""
    if state[L_SLOPE_KNOWN] == 0.0 or state[L_E2_N] < LIFT_MIN_SAMPLES or state[L_W] <= 0.0:
        return False
    return t - state[L_T] <= LIFT_TAU_S


@njit(cache=True, error_model="numpy")
def predict(state, t, x):
    """One fit's (``state``, shape (N_LIFT,)) alpha or beta (rad) at time ``t`` (s) and regressor
    ``x``, and its measurement variance (rad^2); NaN, NaN when the fit is not :func:`ready`."""
    if not ready(state, t):
        return np.nan, np.nan
    w = state[L_W]
    mean_x, mean_y = state[L_X] / w, state[L_Y] / w
    return mean_y + state[L_SLOPE] * (x - mean_x), LIFT_R_FACTOR * state[L_E2]


@njit(cache=True, error_model="numpy")
def speed_error(state, t, x, alpha_rad, tas_m_s, v_min_m_s):
    """The model's airspeed ``tas_m_s`` less the airspeed the alpha fit (``state``) gives for the
    vanes' ``alpha_rad`` at the load factor of regressor ``x`` (m/s), and the variance of that
    airspeed as a measurement (m^2/s^2: the fit's own prediction errors through the relation,
    times :data:`LIFT_R_FACTOR`); NaN, NaN when the fit is not :func:`ready`, or either regressor
    is below :data:`WITNESS_MIN_REGRESSOR` of the fit's mean (a load factor near zero says little
    about the speed).

    The fit's sums say which regressor the vanes' alpha belongs to, ``x_vanes``: the regression
    of the regressor on alpha (the vanes are the precise side; the load factor carries unsteady
    lift, and inverting the fit of alpha on it would stretch every change of alpha by the
    attenuation of that slope). The regressor scales as ``1 / V^2`` at a given load factor, so the
    lift's airspeed is ``V sqrt(x / x_vanes)``. A gust moves the probes and the lift alike (this
    stays near zero); a common error of the pitots moves the model's airspeed and not the lift.
    """
    if not ready(state, t):
        return np.nan, np.nan
    w = state[L_W]
    mean_x, mean_y = state[L_X] / w, state[L_Y] / w
    sxy = state[L_XY] - state[L_X] * state[L_Y] / w
    syy = state[L_YY] - state[L_Y] * state[L_Y] / w
    if not (syy > 0.0 and sxy * state[L_SLOPE] > 0.0):
        return np.nan, np.nan
    x_per_alpha = sxy / syy
    x_vanes = mean_x + (alpha_rad - mean_y) * x_per_alpha
    floor = WITNESS_MIN_REGRESSOR * mean_x
    if not (floor > 0.0 and x > floor and x_vanes > floor):
        return np.nan, np.nan
    v = max(tas_m_s, v_min_m_s)
    v_lift = v * math.sqrt(x / x_vanes)
    # d v_lift / d alpha = -v_lift x_per_alpha / (2 x_vanes)
    per_alpha = 0.5 * v_lift * x_per_alpha / x_vanes
    return v - v_lift, LIFT_R_FACTOR * state[L_E2] * per_alpha * per_alpha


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
