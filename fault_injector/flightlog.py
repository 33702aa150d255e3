"""Triplex telemetry logs: simulated or corrupted flights written as .tlog, with their truth manifest.

The log follows DESIGN.md's triplex convention: NAMED_VALUE_FLOAT ``TAS1..N`` (true airspeed,
m/s), ``AOA1..N`` and ``SSA1..N`` (degrees), beside HIGHRES_IMU (or RAW_IMU, mG and mrad/s),
ATTITUDE, VFR_HUD (probe 1 as EAS), AOA_SSA (probe 1), SCALED_PRESSURE and GLOBAL_POSITION_INT.
Times are the vehicle's boot clock: the flight starts ``BOOT_OFFSET_S`` after boot.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

from adsmon.core.config import MONITORED

from .faults import RANGE, Corruptor, Fault
from .simulate import SimulatedFlight
from .tlog import TlogWriter
from .triplex import TriplexConfig, TriplexEmulator

BOOT_OFFSET_S = 100.0
#: Receive stamps: a fixed UNIX time plus the boot clock (deterministic logs).
RECEIVE_EPOCH_S = 1.767e9
MG = 9.80665 / 1000.0
#: MAV_LANDED_STATE values of EXTENDED_SYS_STATE.
LANDED_STATE_ON_GROUND, LANDED_STATE_IN_AIR = 1, 2


@dataclass(frozen=True)
class SensorSuite:
    """Sensor models of a simulated flight (noise per sample, SI) and message rates.

    Defaults: accel 0.01 m/s^2 and gyro 0.01 deg/s white noise (as Lu et al. use for this method),
    no IMU bias, scale error or vibration, attitude 0.1 deg, an exact GPS velocity; air-data noise
    is the triplex emulator's (0.1 m/s, 0.1 deg). The world-mismatch rows of ``adsmon evaluate``
    draw the other fields per seed.

    Attributes
    ----------
    accel_sigma_m_s2, gyro_sigma_rad_s : float
        White noise per sample.
    accel_bias_m_s2, gyro_bias_rad_s : tuple of 3 float
        Constant bias per axis at the start (m/s^2, rad/s).
    accel_bias_walk, gyro_bias_walk : float
        Bias random walk, m/s^2/sqrt(s) and rad/s/sqrt(s) (the bias drifts from its start value).
    accel_scale_error, gyro_scale_error : tuple of 3 float
        Scale-factor error per axis (0.01: the axis reads 1 % high).
    vibration_m_s2 : tuple of 3 float
        RMS of a narrow-band accelerometer noise per axis (engine and structure vibration).
    vibration_hz, vibration_bandwidth_hz : float
        Its centre frequency and -3 dB bandwidth, Hz (a second-order resonator driven by white noise).
    gps_velocity_sigma_m_s : float
        White noise on the GPS ground velocity per sample (NED).
    gps_velocity_lag_s : float
        First-order lag of the GPS ground velocity (a receiver's filter), s.
    heading_bias_rad, heading_sigma_rad : float
        A constant error of the heading (an autopilot's yaw from a compass) and its white noise per
        sample, rad (none by default: the heading as flown).
    """

    accel_sigma_m_s2: float = 0.01
    gyro_sigma_rad_s: float = math.radians(0.01)
    accel_bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude_sigma_rad: float = math.radians(0.1)
    air_rate_hz: float = 50.0
    position_rate_hz: float = 10.0
    imu_message: str = "HIGHRES_IMU"
    accel_bias_walk: float = 0.0
    gyro_bias_walk: float = 0.0
    accel_scale_error: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_scale_error: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_hz: float = 12.0
    vibration_bandwidth_hz: float = 1.0
    gps_velocity_sigma_m_s: float = 0.0
    gps_velocity_lag_s: float = 0.0
    heading_bias_rad: float = 0.0
    heading_sigma_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.imu_message not in ("HIGHRES_IMU", "RAW_IMU"):
            raise ValueError(f"imu_message must be HIGHRES_IMU or RAW_IMU, not {self.imu_message!r}")
        if not 1.0 <= self.air_rate_hz <= 1000.0:
            raise ValueError(f"air_rate_hz {self.air_rate_hz} outside 1-1000 Hz")
        if self.vibration_hz <= 0 or self.vibration_bandwidth_hz <= 0:
            raise ValueError("vibration_hz and vibration_bandwidth_hz must be > 0")
        if self.gps_velocity_lag_s < 0 or self.accel_bias_walk < 0 or self.gyro_bias_walk < 0:
            raise ValueError("gps_velocity_lag_s and the bias walks must be >= 0")


def imu_errors(
    t: np.ndarray, sensors: SensorSuite, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The IMU's additive error and scale factor per sample.

    Parameters
    ----------
    t : ndarray, shape (n,)
        IMU sample times, s.
    sensors : SensorSuite
    rng : numpy.random.Generator

    Returns
    -------
    additive : ndarray, shape (n, 6)
        Bias (with its random walk) plus white noise plus vibration; m/s^2 then rad/s.
    scale : ndarray, shape (6,)
        ``1 + scale error`` per axis.
    """
    n = len(t)
    noise = np.array([sensors.accel_sigma_m_s2] * 3 + [sensors.gyro_sigma_rad_s] * 3)
    bias = np.array(sensors.accel_bias_m_s2 + sensors.gyro_bias_rad_s)
    additive = bias + rng.normal(size=(n, 6)) * noise  # first, as before: default flights unchanged
    walk = np.array([sensors.accel_bias_walk] * 3 + [sensors.gyro_bias_walk] * 3)
    if n > 1 and walk.any():
        dt = np.diff(t, prepend=t[0])
        additive += np.cumsum(rng.normal(size=(n, 6)) * np.sqrt(dt)[:, None], axis=0) * walk
    if n > 1 and any(sensors.vibration_m_s2):
        additive[:, :3] += _narrow_band(t, sensors, rng) * np.array(sensors.vibration_m_s2)
    scale = 1.0 + np.array(sensors.accel_scale_error + sensors.gyro_scale_error)
    return additive, scale


def _narrow_band(t: np.ndarray, sensors: SensorSuite, rng: np.random.Generator) -> np.ndarray:
    """Unit-RMS narrow-band noise, shape (n, 3): white noise through a resonator at vibration_hz."""
    dt = float(np.median(np.diff(t)))
    w0 = 2 * math.pi * min(sensors.vibration_hz, 0.45 / dt)
    r = math.exp(-math.pi * sensors.vibration_bandwidth_hz * dt)
    a1, a2 = 2 * r * math.cos(w0 * dt), -r * r
    y = lfilter([1.0], [1.0, -a1, -a2], rng.normal(size=(len(t), 3)), axis=0)
    rms = np.sqrt(np.mean(y**2, axis=0))
    return y / np.where(rms > 0, rms, 1.0)


def lagged(t: np.ndarray, x: np.ndarray, tau_s: float) -> np.ndarray:
    """First-order lag of ``x`` (shape (n, ...)) with time constant ``tau_s`` (0: unchanged)."""
    if tau_s <= 0 or len(t) < 2:
        return x
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(t)):
        a = math.exp(-(t[k] - t[k - 1]) / tau_s)
        y[k] = a * y[k - 1] + (1 - a) * x[k]
    return y


@dataclass
class TriplexFlight:
    """Everything a triplex log holds, on the boot clock (s), SI units.

    ``probes`` maps a variable to ``(t (m,), values (N, m), present (N, m))``. ``extra`` may hold
    ``landed``: the landed state (bool, shape (k,)) at ``t_slow`` (a flight from the ground).
    """

    t_imu: np.ndarray
    imu: np.ndarray
    t_attitude: np.ndarray
    attitude: np.ndarray  # (n_att, 3): phi, theta, psi
    probes: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    t_slow: np.ndarray  # position/pressure times
    position: np.ndarray  # (k, 3): lat rad, lon rad, alt m
    ground_velocity: np.ndarray  # (k, 3) NED m/s
    pressure: np.ndarray  # (k, 2): Pa, K
    eas2tas: np.ndarray  # (m,) at the air-data times
    extra: dict = field(default_factory=dict)


def simulated_flight_streams(
    flight: SimulatedFlight, faults: list[Fault], seed: int, sensors: SensorSuite, triplex: TriplexConfig
) -> tuple[TriplexFlight, np.ndarray]:
    """Sensor readings of a simulated flight, probes emulated and corrupted.

    Returns
    -------
    streams : TriplexFlight
    truth : ndarray, shape (n, 6)
        Boot time and the true ``[V_TAS, alpha, beta, phi, theta]`` at every IMU sample.
    """
    rng = np.random.default_rng([seed, 1])
    t = flight.t + BOOT_OFFSET_S
    n = len(t)
    additive, scale = imu_errors(t, sensors, np.random.default_rng([seed, 1]))
    rng.normal(size=(n, 6))  # the same attitude noise as before the IMU error model
    imu = flight.imu * scale + additive
    att = np.stack([flight.state[:, 3], flight.state[:, 4], flight.psi], axis=1)
    att[:, :2] += rng.normal(size=(n, 2)) * sensors.attitude_sigma_rad
    # Its own stream, so that the other sensors' draws are as before the heading had an error.
    heading_noise = np.random.default_rng([seed, 7]).normal(size=n) * sensors.heading_sigma_rad
    att[:, 2] = np.remainder(att[:, 2] + sensors.heading_bias_rad + heading_noise + np.pi, 2 * np.pi) - np.pi
    sim_rate = flight.spec.rate_hz
    air_idx = np.arange(0, n, max(1, int(round(sim_rate / sensors.air_rate_hz))))
    slow_idx = np.arange(0, n, max(1, int(round(sim_rate / sensors.position_rate_hz))))
    emulator = TriplexEmulator(triplex, Corruptor(faults, seed), seed)
    probes = {}
    for v, name in enumerate(MONITORED):
        values, present = emulator.probes(name, t[air_idx], flight.state[air_idx, v])
        probes[name] = (t[air_idx], values, present)
    streams = TriplexFlight(
        t_imu=t,
        imu=imu,
        t_attitude=t,
        attitude=att,
        probes=probes,
        t_slow=t[slow_idx],
        position=np.stack([flight.latitude, flight.longitude, flight.altitude], axis=1)[slow_idx],
        ground_velocity=_gps_velocity(t[slow_idx], flight.ground_velocity[slow_idx], sensors, seed),
        pressure=np.stack([flight.pressure, flight.temperature], axis=1)[slow_idx],
        eas2tas=(flight.state[:, 0] / np.maximum(flight.eas, 1e-3))[air_idx],
    )
    if flight.on_ground is not None and np.asarray(flight.on_ground).any():
        # What an autopilot's landed detector says (EXTENDED_SYS_STATE), at the position rate.
        streams.extra["landed"] = np.asarray(flight.on_ground, dtype=bool)[slow_idx]
    return streams, np.concatenate([t[:, None], flight.state], axis=1)


def _gps_velocity(t: np.ndarray, velocity: np.ndarray, sensors: SensorSuite, seed: int) -> np.ndarray:
    """The receiver's ground velocity: lagged, then noisy, shape (k, 3)."""
    out = lagged(t, velocity, sensors.gps_velocity_lag_s)
    if sensors.gps_velocity_sigma_m_s > 0:
        out = out + np.random.default_rng([seed, 2]).normal(0.0, sensors.gps_velocity_sigma_m_s, out.shape)
    return out


def write_triplex_tlog(path: str | Path, flight: TriplexFlight, imu_message: str = "HIGHRES_IMU") -> int:
    """Write a triplex flight as a .tlog (messages in time order). Returns the message count."""
    events: list[tuple[float, int, tuple]] = []
    for k, tk in enumerate(flight.t_imu):
        events.append((tk, 0, ("imu", k)))
    for k, tk in enumerate(flight.t_attitude):
        events.append((tk, 1, ("attitude", k)))
    rate_index = np.clip(np.searchsorted(flight.t_imu, flight.t_attitude, side="right") - 1, 0, None)
    t_air = next(iter(flight.probes.values()))[0] if flight.probes else np.array([])
    for j, tj in enumerate(t_air):
        events.append((tj, 2, ("air", j)))
    for j, tj in enumerate(flight.t_slow):
        events.append((tj, 3, ("slow", j)))
    if len(flight.t_imu):  # a heartbeat a second, as an autopilot sends
        for tj in np.arange(flight.t_imu[0], flight.t_imu[-1], 1.0):
            events.append((tj, -1, ("heartbeat", 0)))
    events.sort(key=lambda e: (e[0], e[1]))
    count = 0
    with TlogWriter(path) as w:
        m = w.mav
        for tk, _, (kind, i) in events:
            ms = int(round(tk * 1000))
            us = int(round(tk * 1e6))
            stamp = RECEIVE_EPOCH_S + tk
            if kind == "heartbeat":
                w.send(stamp, m.heartbeat_encode(1, 8, 0, 0, 4))  # fixed wing, generic autopilot
            elif kind == "imu":
                ax, ay, az, p, q, r = flight.imu[i]
                if imu_message == "HIGHRES_IMU":
                    w.send(
                        stamp, m.highres_imu_encode(us, ax, ay, az, p, q, r, 0, 0, 0, 0, 0, 0, 0, 0b111111, 0)
                    )
                else:
                    w.send(
                        stamp,
                        m.raw_imu_encode(
                            us,
                            *(int(round(a / MG)) for a in (ax, ay, az)),
                            *(int(round(w_ * 1000)) for w_ in (p, q, r)),
                            0,
                            0,
                            0,
                            0,
                            0,
                        ),
                    )
                count += 1
            elif kind == "attitude":
                phi, theta, psi = flight.attitude[i]
                p, q, r = flight.imu[rate_index[i], 3:]
                w.send(stamp, m.attitude_encode(ms, phi, theta, psi, p, q, r))
                count += 1
            elif kind == "air":
                count += _write_air(w, flight, i, ms, us, stamp)
            else:
                lat, lon, alt = flight.position[i]
                vn, ve, vd = flight.ground_velocity[i]
                press, temp = flight.pressure[i]
                w.send(
                    stamp,
                    m.global_position_int_encode(
                        ms,
                        int(round(math.degrees(lat) * 1e7)),
                        int(round(math.degrees(lon) * 1e7)),
                        int(round(alt * 1000)),
                        int(round(alt * 1000)),
                        int(round(vn * 100)),
                        int(round(ve * 100)),
                        int(round(vd * 100)),
                        65535,
                    ),
                )
                w.send(
                    stamp,
                    m.scaled_pressure_encode(ms, press / 100.0, 0.0, int(round((temp - 273.15) * 100)), 0),
                )
                count += 2
                if "landed" in flight.extra:
                    on_ground = bool(flight.extra["landed"][i])
                    landed_state = LANDED_STATE_ON_GROUND if on_ground else LANDED_STATE_IN_AIR
                    w.send(stamp, m.extended_sys_state_encode(0, landed_state))
                    count += 1
    return count


def _write_air(w: TlogWriter, flight: TriplexFlight, j: int, ms: int, us: int, stamp: float) -> int:
    m = w.mav
    count = 0
    first: dict[str, float] = {}
    for name, prefix in (("tas", "TAS"), ("alpha", "AOA"), ("beta", "SSA")):
        if name not in flight.probes:
            continue
        _, values, present = flight.probes[name]
        for p in range(values.shape[0]):
            if not present[p, j]:
                continue
            value = values[p, j] if name == "tas" else math.degrees(values[p, j])
            if p == 0:
                first[name] = values[p, j]
            w.send(stamp, m.named_value_float_encode(ms, f"{prefix}{p + 1}".encode(), value))
            count += 1
    if "tas" in first:
        eas = first["tas"] / flight.eas2tas[j]
        w.send(stamp, m.vfr_hud_encode(eas, eas, 90, 50, 0.0, 0.0))
        count += 1
    if "alpha" in first and "beta" in first:
        w.send(stamp, m.aoa_ssa_encode(us, math.degrees(first["alpha"]), math.degrees(first["beta"])))
        count += 1
    return count


def manifest(seed: int, faults: list[Fault], **extra) -> dict:
    """The truth manifest of DESIGN.md (``NAME.faults.json``), with extra context keys."""
    return {
        "seed": seed,
        "range": {k: list(v) for k, v in RANGE.items()},
        "faults": [f.manifest() for f in faults],
        **extra,
    }


def write_outputs(
    out: str | Path,
    streams: TriplexFlight,
    faults: list[Fault],
    seed: int,
    imu_message: str,
    truth: np.ndarray | None,
    **context,
) -> dict:
    """Write ``OUT.tlog``, ``OUT.faults.json`` and (with a truth) ``OUT.truth.npz``; return the manifest."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_triplex_tlog(out, streams, imu_message)
    doc = manifest(seed, faults, **context)
    stem = out.with_suffix("")
    Path(f"{stem}.faults.json").write_text(json.dumps(doc, indent=1) + "\n")
    if truth is not None:
        np.savez_compressed(
            f"{stem}.truth.npz",
            t=truth[:, 0],
            tas=truth[:, 1],
            alpha=truth[:, 2],
            beta=truth[:, 3],
            phi=truth[:, 4],
            theta=truth[:, 5],
        )
    return doc


def spec_dict(obj) -> dict:
    """A frozen dataclass as a JSON-ready dict."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(obj).items()}
