"""Aircraft kinematics of the paper, equations 12-16, as plain numpy functions.

State ``x = [V_TAS, alpha, beta, phi, theta]`` (m/s, rad, rad, rad, rad).
Input ``u = [Ax, Ay, Az, p, q, r]``: specific force at the centre of gravity in the FRD body frame
(m/s^2; level flight at rest reads ``(0, 0, -g)``) and body rates (rad/s).

``xdot = f(x) + G(x) u`` where ``f`` is the gravity term and ``G`` maps the inputs. These readable
functions are the reference; :mod:`adsmon.core.kernel` holds the same equations in scalar form for
the compiled hot loop, and a test checks that both agree.

Numerical guards: the airspeed is floored at ``v_min`` and ``cos(beta)``, ``cos(theta)`` are kept
away from zero (:func:`guarded`), so no formula divides by zero.
"""

from __future__ import annotations

import numpy as np

STATE_NAMES = ("tas", "alpha", "beta", "phi", "theta")
INPUT_NAMES = ("ax", "ay", "az", "p", "q", "r")
N_STATES = 5
N_INPUTS = 6
#: Smallest |cos| used in a division (beta or theta at +-89.94 deg).
COS_FLOOR = 1e-3
#: Default airspeed floor, m/s: below it the alpha/beta equations are ill-conditioned.
V_MIN_DEFAULT = 1.0


def guarded(x: np.ndarray, v_min: float = V_MIN_DEFAULT) -> tuple[float, float, float]:
    """Return the floored airspeed and the guarded cosines of beta and theta.

    Parameters
    ----------
    x : ndarray, shape (5,)
        State.
    v_min : float
        Airspeed floor, m/s.

    Returns
    -------
    v, cos_beta, cos_theta : float
        ``max(V, v_min)`` and the cosines with ``|cos| >= COS_FLOOR`` (sign kept).
    """
    v = max(float(x[0]), v_min)
    cb = float(np.cos(x[2]))
    ct = float(np.cos(x[4]))
    cb = cb if abs(cb) >= COS_FLOOR else np.copysign(COS_FLOOR, cb)
    ct = ct if abs(ct) >= COS_FLOOR else np.copysign(COS_FLOOR, ct)
    return v, cb, ct


def drift(x: np.ndarray, g: float, v_min: float = V_MIN_DEFAULT) -> np.ndarray:
    """Gravity term ``f(x)`` of equations 12-16.

    Parameters
    ----------
    x : ndarray, shape (5,)
        State.
    g : float
        Local effective gravity, m/s^2.
    v_min : float
        Airspeed floor, m/s.

    Returns
    -------
    ndarray, shape (5,)
    """
    v, cb, ct = guarded(x, v_min)
    _, a, b, ph, th = x
    sa, ca, sb = np.sin(a), np.cos(a), np.sin(b)
    sp, cp, st = np.sin(ph), np.cos(ph), np.sin(th)
    return np.array(
        [
            g * (-st * ca * cb + sp * ct * sb + cp * ct * sa * cb),
            g / (v * cb) * (cp * ct * ca + st * sa),
            g / v * (st * ca * sb + sp * ct * cb - cp * ct * sa * sb),
            0.0,
            0.0,
        ]
    )


def input_matrix(x: np.ndarray, v_min: float = V_MIN_DEFAULT) -> np.ndarray:
    """Input matrix ``G(x)`` of equations 12-16.

    Parameters
    ----------
    x : ndarray, shape (5,)
        State.
    v_min : float
        Airspeed floor, m/s.

    Returns
    -------
    ndarray, shape (5, 6)
    """
    v, cb, ct = guarded(x, v_min)
    _, a, b, ph, _th = x
    sa, ca, sb = np.sin(a), np.cos(a), np.sin(b)
    sp, cp = np.sin(ph), np.cos(ph)
    tb, tt = sb / cb, np.sin(x[4]) / ct
    return np.array(
        [
            [ca * cb, sb, sa * cb, 0.0, 0.0, 0.0],
            [-sa / (v * cb), 0.0, ca / (v * cb), -tb * ca, 1.0, -tb * sa],
            [-ca * sb / v, cb / v, -sa * sb / v, sa, 0.0, -ca],
            [0.0, 0.0, 0.0, 1.0, sp * tt, cp * tt],
            [0.0, 0.0, 0.0, 0.0, cp, -sp],
        ]
    )


def state_derivative(x: np.ndarray, u: np.ndarray, g: float, v_min: float = V_MIN_DEFAULT) -> np.ndarray:
    """``xdot = f(x) + G(x) u``.

    Parameters
    ----------
    x : ndarray, shape (5,)
    u : ndarray, shape (6,)
    g : float
        Gravity, m/s^2.
    v_min : float
        Airspeed floor, m/s.

    Returns
    -------
    ndarray, shape (5,)
    """
    return drift(x, g, v_min) + input_matrix(x, v_min) @ u


def state_jacobian(x: np.ndarray, u: np.ndarray, g: float, v_min: float = V_MIN_DEFAULT) -> np.ndarray:
    """Analytic Jacobian ``F = d(f(x) + G(x) u)/dx`` (equation 20).

    Parameters
    ----------
    x : ndarray, shape (5,)
    u : ndarray, shape (6,)
    g : float
        Gravity, m/s^2.
    v_min : float
        Airspeed floor, m/s (below it the derivative w.r.t. V is that of the floored formula).

    Returns
    -------
    ndarray, shape (5, 5)
    """
    v, cb, ct = guarded(x, v_min)
    _, a, b, ph, th = x
    ax, ay, az, p, q, r = u
    sa, ca, sb = np.sin(a), np.cos(a), np.sin(b)
    sp, cp, st = np.sin(ph), np.cos(ph), np.sin(th)
    tb, tt = sb / cb, st / ct
    jac = np.zeros((5, 5))
    # V_TAS row (eq. 12)
    jac[0, 1] = g * (st * sa * cb + cp * ct * ca * cb) - ax * sa * cb + az * ca * cb
    jac[0, 2] = g * (st * ca * sb + sp * ct * cb - cp * ct * sa * sb) - ax * ca * sb + ay * cb - az * sa * sb
    jac[0, 3] = g * (cp * ct * sb - sp * ct * sa * cb)
    jac[0, 4] = g * (-ct * ca * cb - sp * st * sb - cp * st * sa * cb)
    # alpha row (eq. 13)
    n_a = g * (cp * ct * ca + st * sa) + az * ca - ax * sa
    jac[1, 0] = -n_a / (v * v * cb) if x[0] > v_min else 0.0
    jac[1, 1] = (g * (-cp * ct * sa + st * ca) - az * sa - ax * ca) / (v * cb) - tb * (-p * sa + r * ca)
    jac[1, 2] = n_a * sb / (v * cb * cb) - (p * ca + r * sa) / (cb * cb)
    jac[1, 3] = -g * sp * ct * ca / (v * cb)
    jac[1, 4] = g * (-cp * st * ca + ct * sa) / (v * cb)
    # beta row (eq. 14)
    n_b = g * (st * ca * sb + sp * ct * cb - cp * ct * sa * sb) - ax * ca * sb + ay * cb - az * sa * sb
    jac[2, 0] = -n_b / (v * v) if x[0] > v_min else 0.0
    jac[2, 1] = (g * (-st * sa * sb - cp * ct * ca * sb) + ax * sa * sb - az * ca * sb) / v + p * ca + r * sa
    jac[2, 2] = (
        g * (st * ca * cb - sp * ct * sb - cp * ct * sa * cb) - ax * ca * cb - ay * sb - az * sa * cb
    ) / v
    jac[2, 3] = g * (cp * ct * cb + sp * ct * sa * sb) / v
    jac[2, 4] = g * (ct * ca * sb - sp * st * cb + cp * st * sa * sb) / v
    # phi row (eq. 15)
    jac[3, 3] = (q * cp - r * sp) * tt
    jac[3, 4] = (q * sp + r * cp) / (ct * ct)
    # theta row (eq. 16)
    jac[4, 3] = -q * sp - r * cp
    return jac


def body_velocity_to_state(uvw: np.ndarray) -> np.ndarray:
    """Airspeed components ``[u, v, w]`` (m/s, body FRD) to ``[V_TAS, alpha, beta]`` (eqs. 9-11).

    Parameters
    ----------
    uvw : ndarray, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    uvw = np.asarray(uvw, dtype=float)
    tas = np.linalg.norm(uvw, axis=-1)
    alpha = np.arctan2(uvw[..., 2], uvw[..., 0])
    beta = np.arcsin(np.clip(uvw[..., 1] / np.maximum(tas, 1e-12), -1.0, 1.0))
    return np.stack([tas, alpha, beta], axis=-1)


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (rad) into ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
