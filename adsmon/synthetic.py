"""Analytic flights with exact inputs: a known truth for tests and benchmarks, no simulator needed.

A manoeuvre gives V_TAS, alpha, beta, phi, theta and the heading as smooth functions of time
(a constant plus sinusoids, a constant heading rate for a turn). Body rates follow from the Euler
angle rates, and the specific force from the airspeed vector (the paper's eq. 8, zero wind):
``A = dV_a/dt + omega x V_a - T_be g``. None of this uses equations 12-16, so integrating those with
these inputs is an independent check of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .core.types import ProbeLayout, StepBatch

Wave = tuple[float, float, float]  # amplitude (SI), frequency (Hz), phase (rad)


@dataclass(frozen=True)
class Channel:
    """``base + rate * t + sum(a * sin(2 pi f t + phase))``."""

    base: float
    rate: float = 0.0
    waves: tuple[Wave, ...] = ()

    def value(self, t: np.ndarray) -> np.ndarray:
        """Value at times ``t``, shape (n,)."""
        out = self.base + self.rate * t
        for a, f, ph in self.waves:
            out = out + a * np.sin(2 * np.pi * f * t + ph)
        return out

    def derivative(self, t: np.ndarray) -> np.ndarray:
        """Time derivative at ``t``, shape (n,)."""
        out = np.full_like(t, self.rate, dtype=float)
        for a, f, ph in self.waves:
            out = out + a * 2 * np.pi * f * np.cos(2 * np.pi * f * t + ph)
        return out


@dataclass(frozen=True)
class Manoeuvre:
    """A flight as analytic channels (SI units)."""

    tas: Channel = field(default_factory=lambda: Channel(230.0))
    alpha: Channel = field(default_factory=lambda: Channel(0.05))
    beta: Channel = field(default_factory=lambda: Channel(0.0))
    phi: Channel = field(default_factory=lambda: Channel(0.0))
    theta: Channel = field(default_factory=lambda: Channel(0.05))
    psi: Channel = field(default_factory=lambda: Channel(0.0))


def pitch_manoeuvre(tas: float = 230.0) -> Manoeuvre:
    """A pitch-up/pitch-down with some roll and sideslip motion (in the spirit of the paper's Fig. 8)."""
    return Manoeuvre(
        tas=Channel(tas, waves=((3.0, 0.02, 0.0),)),
        alpha=Channel(0.05, waves=((0.03, 0.1, 0.0), (0.005, 0.5, 1.0))),
        beta=Channel(0.0, waves=((0.01, 0.15, 0.3),)),
        phi=Channel(0.0, waves=((0.2, 0.05, 0.0),)),
        theta=Channel(0.05, waves=((0.08, 0.1, 0.2),)),
        psi=Channel(0.0, waves=((0.1, 0.03, 0.0),)),
    )


def coordinated_turn(tas: float = 60.0, bank_rad: float = 0.4, g: float = 9.80665) -> Manoeuvre:
    """A steady level turn: constant bank, heading rate g tan(phi) / V, no sideslip."""
    return Manoeuvre(
        tas=Channel(tas),
        alpha=Channel(0.06),
        beta=Channel(0.0),
        phi=Channel(bank_rad),
        theta=Channel(0.06),
        psi=Channel(0.0, rate=g * np.tan(bank_rad) / tas),
    )


def truth(m: Manoeuvre, t: np.ndarray, g: float = 9.80665) -> tuple[np.ndarray, np.ndarray]:
    """States and exact inputs of a manoeuvre.

    Parameters
    ----------
    m : Manoeuvre
    t : ndarray, shape (n,)
        Times, s.
    g : float
        Gravity, m/s^2.

    Returns
    -------
    x : ndarray, shape (n, 5)
        ``[V_TAS, alpha, beta, phi, theta]``.
    u : ndarray, shape (n, 6)
        ``[Ax, Ay, Az, p, q, r]`` (specific force FRD, m/s^2; body rates, rad/s).
    """
    t = np.asarray(t, dtype=float)
    V, a, b = m.tas.value(t), m.alpha.value(t), m.beta.value(t)
    ph, th = m.phi.value(t), m.theta.value(t)
    Vd, ad, bd = m.tas.derivative(t), m.alpha.derivative(t), m.beta.derivative(t)
    phd, thd, psd = m.phi.derivative(t), m.theta.derivative(t), m.psi.derivative(t)
    p = phd - psd * np.sin(th)
    q = thd * np.cos(ph) + psd * np.cos(th) * np.sin(ph)
    r = -thd * np.sin(ph) + psd * np.cos(th) * np.cos(ph)
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    vel = np.stack([V * ca * cb, V * sb, V * sa * cb], axis=-1)
    vel_dot = np.stack(
        [
            Vd * ca * cb - V * sa * ad * cb - V * ca * sb * bd,
            Vd * sb + V * cb * bd,
            Vd * sa * cb + V * ca * ad * cb - V * sa * sb * bd,
        ],
        axis=-1,
    )
    omega = np.stack([p, q, r], axis=-1)
    gravity_body = g * np.stack([-np.sin(th), np.sin(ph) * np.cos(th), np.cos(ph) * np.cos(th)], axis=-1)
    spec_force = vel_dot + np.cross(omega, vel) - gravity_body
    x = np.stack([V, a, b, ph, th], axis=-1)
    u = np.concatenate([spec_force, omega], axis=-1)
    return x, u


@dataclass(frozen=True)
class SensorNoise:
    """Per-sample noise standard deviations (SI) and rates of a synthetic sensor suite."""

    accel: float = 0.01
    gyro: float = np.radians(0.01)
    tas: float = 0.1
    angle: float = np.radians(0.1)
    attitude: float = np.radians(0.1)
    imu_rate_hz: float = 100.0
    air_every: int = 1  # air data on every n-th IMU step
    attitude_every: int = 1


def flight_batch(
    m: Manoeuvre,
    duration_s: float,
    layout: ProbeLayout | None = None,
    noise: SensorNoise | None = None,
    seed: int = 0,
    g: float = 9.80665,
    t0: float = 0.0,
) -> tuple[StepBatch, np.ndarray]:
    """A noisy multi-probe :class:`StepBatch` of a manoeuvre, and its true states.

    Returns
    -------
    batch : StepBatch
    x_true : ndarray, shape (n, 5)
    """
    layout = layout or ProbeLayout()
    noise = noise or SensorNoise()
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * noise.imu_rate_hz)) + 1
    t = t0 + np.arange(n) / noise.imu_rate_hz
    x, u = truth(m, t - t0, g)
    imu = u + rng.normal(size=u.shape) * np.array([noise.accel] * 3 + [noise.gyro] * 3)
    var = layout.variable_index
    sig = np.array([noise.tas, noise.angle, noise.angle])[var]
    probes = x[:, var] + rng.normal(size=(n, layout.n_probes)) * sig
    fresh = np.zeros((n, layout.n_probes), dtype=bool)
    fresh[:: noise.air_every] = True
    att = x[:, 3:5] + rng.normal(size=(n, 2)) * noise.attitude
    att_fresh = np.zeros(n, dtype=bool)
    att_fresh[:: noise.attitude_every] = True
    return StepBatch(t, imu, att, att_fresh, probes, fresh, np.full(n, g)), x
