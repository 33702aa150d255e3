"""Whole flights with a known truth, simulated with JSBSim (the only module that imports it).

By default (``FlightSpec.earth = "flat"``) the planet is flat and still: JSBSim is given a sphere a
thousand times the Earth's radius that does not rotate, with GM set so that gravity equals WGS-84
normal gravity at the flight's latitude and altitude. That is the world of the paper's kinematics
(eqs. 5-16, and of the RECOVER benchmark): Coriolis and transport-rate terms of a round, rotating
Earth (about 0.03 m/s^2 for an airliner) are left out, so the truth satisfies equations 12-16 up to
the integration error (a test checks it over 60 s). Specific force is the total non-gravitational
force on the aircraft over its mass, at the centre of gravity, body FRD.

With ``earth = "wgs84"`` JSBSim's own rotating WGS-84 ellipsoid (J2 gravity) is flown instead: the
truth then carries the Coriolis, centripetal and transport-rate terms the paper's model leaves out,
and the body rates are inertial ones (what a gyro measures: ``velocities/pi-rad_sec``...), not the
rates relative to the Earth.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adsmon.core.gravity import normal_gravity

FT = 0.3048
KT = 0.514444
#: Sphere radius of the flat planet, m.
FLAT_RADIUS_M = 6.378137e9

AIRCRAFT = {
    # name: (altitude m, TAS m/s, elevator doublet size, aileron doublet size)
    "B747": (9144.0, 247.0, 0.06, 0.15),
    "c172p": (1500.0, 55.0, 0.10, 0.20),
}
#: Manoeuvres flown from a trimmed cruise.
AIRBORNE_MANOEUVRES = ("cruise", "pitch", "roll-doublet", "turn", "climb")
MANOEUVRES = (*AIRBORNE_MANOEUVRES, "takeoff")
#: Aircraft that can fly ``takeoff`` from a runway: (rotation speed kt, climb pitch deg).
TAKEOFF = {"c172p": (55.0, 8.0)}
TURBULENCE = {"none": 0, "light": 3, "moderate": 4, "severe": 6}  # MIL-F-8785C exceedance index
TURBULENCE_WIND_20FT_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
EARTHS = ("flat", "wgs84")


class SimulationError(RuntimeError):
    """JSBSim could not fly the requested flight (one line)."""


@dataclass(frozen=True)
class FlightSpec:
    """One simulated flight.

    Attributes
    ----------
    aircraft : str
        A JSBSim model shipped with the jsbsim package (``B747``, ``c172p``, ...).
    seconds : float
    manoeuvre : str
        ``cruise``, ``pitch`` (the paper's Fig. 8 pitch-up/pitch-down), ``roll-doublet``, ``turn``
        (a 25 deg banked level turn), ``climb``, or ``takeoff`` (aircraft of :data:`TAKEOFF`: on the
        runway, brakes on and engine idling until ``manoeuvre_at_s``, then full throttle, rotation
        and a climb; ``altitude_m`` is the runway's elevation, 0 when None).
    rate_hz : float
        Simulation and IMU rate.
    wind_north_m_s, wind_east_m_s : float
        Constant wind.
    turbulence : str
        ``none``, ``light``, ``moderate``, ``severe`` (JSBSim's MIL-spec model).
    latitude_deg, longitude_deg : float
    altitude_m, tas_m_s : float or None
        None: the aircraft's cruise default.
    manoeuvre_at_s : float
        When the manoeuvre starts.
    settle_s : float
        Flown (and not recorded) before t = 0, after the wind comes on: the trim is for still air,
        so a wind switched on at t = 0 is a step gust; settling makes it a constant wind.
    earth : str
        ``flat`` (a still planet, the paper's world) or ``wgs84`` (JSBSim's rotating ellipsoid).
    amplitude : float
        Scales the manoeuvre: doublet sizes, the turn's bank and the climb's elevator (1: nominal).
    heading_deg : float
        True heading at the start.
    turbulence_seed : int
        JSBSim's random seed (``simulation/randomseed``): distinct turbulence realisations; 0 keeps
        JSBSim's default seed.
    gust_at_s : float or None
        A gust front: the wind changes by ``gust_north_m_s``/``gust_east_m_s``/``gust_down_m_s``
        linearly over ``gust_rise_s`` from this time (recorded clock, s) and stays; None: none.
    """

    aircraft: str = "B747"
    seconds: float = 60.0
    manoeuvre: str = "cruise"
    rate_hz: float = 100.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    turbulence: str = "none"
    latitude_deg: float = 52.0
    longitude_deg: float = 4.4
    altitude_m: float | None = None
    tas_m_s: float | None = None
    manoeuvre_at_s: float = 10.0
    settle_s: float = 0.0
    earth: str = "flat"
    amplitude: float = 1.0
    heading_deg: float = 90.0
    turbulence_seed: int = 0
    gust_at_s: float | None = None
    gust_north_m_s: float = 0.0
    gust_east_m_s: float = 0.0
    gust_down_m_s: float = 0.0
    gust_rise_s: float = 1.0

    def __post_init__(self) -> None:
        if self.manoeuvre not in MANOEUVRES:
            raise SimulationError(f"unknown manoeuvre '{self.manoeuvre}' ({', '.join(MANOEUVRES)})")
        if self.turbulence not in TURBULENCE:
            raise SimulationError(f"unknown turbulence '{self.turbulence}' ({', '.join(TURBULENCE)})")
        if not 10.0 <= self.rate_hz <= 1000.0:
            raise SimulationError(f"rate_hz {self.rate_hz} outside 10-1000 Hz")
        if self.earth not in EARTHS:
            raise SimulationError(f"unknown earth '{self.earth}' ({', '.join(EARTHS)})")
        if not 0.0 < self.amplitude <= 3.0:
            raise SimulationError(f"manoeuvre amplitude {self.amplitude} outside (0, 3]")
        if self.gust_rise_s <= 0.0:
            raise SimulationError(f"gust_rise_s {self.gust_rise_s} must be > 0")


@dataclass
class SimulatedFlight:
    """Truth at every simulation step (SI, body FRD, NED).

    Attributes
    ----------
    spec : FlightSpec
    t : ndarray, shape (n,)
        s from the start (the log adds its own boot offset).
    state : ndarray, shape (n, 5)
        ``[V_TAS, alpha, beta, phi, theta]``.
    psi : ndarray, shape (n,)
        Heading, rad.
    imu : ndarray, shape (n, 6)
        Exact specific force (m/s^2) and body rates (rad/s).
    latitude, longitude : ndarray, shape (n,)
        rad (nominal on the flat planet, which keeps the declared latitude; flown on WGS-84).
    altitude : ndarray, shape (n,)
        m above sea level.
    ground_velocity : ndarray, shape (n, 3)
        NED, m/s.
    pressure, temperature : ndarray, shape (n,)
        Static pressure (Pa) and temperature (K).
    eas : ndarray, shape (n,)
        Equivalent airspeed, m/s.
    on_ground : ndarray of bool, shape (n,)
        Weight on any wheel (JSBSim's ``gear/unit[i]/WOW``).
    gravity : float
        m/s^2 (WGS-84 normal gravity at the start).
    wind : ndarray, shape (n, 3)
        The steady wind NED (m/s) at each step, gust front included (turbulence not).
    """

    spec: FlightSpec
    t: np.ndarray
    state: np.ndarray
    psi: np.ndarray
    imu: np.ndarray
    latitude: np.ndarray
    longitude: np.ndarray
    altitude: np.ndarray
    ground_velocity: np.ndarray
    pressure: np.ndarray
    temperature: np.ndarray
    eas: np.ndarray
    gravity: float
    wind: np.ndarray | None = None
    on_ground: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


def _planet_file(gravity: float, altitude_m: float) -> str:
    r_ft = (FLAT_RADIUS_M + altitude_m) / FT
    gm = gravity / FT * r_ft**2
    text = f"""<?xml version="1.0"?>
<planet name="flat still earth">
  <semimajor_axis unit="FT"> {FLAT_RADIUS_M / FT:.6f} </semimajor_axis>
  <semiminor_axis unit="FT"> {FLAT_RADIUS_M / FT:.6f} </semiminor_axis>
  <rotation_rate unit="RAD/SEC"> 0.0 </rotation_rate>
  <GM unit="FT3/SEC2"> {gm:.12e} </GM>
  <J2> 0.0 </J2>
</planet>
"""
    fd, path = tempfile.mkstemp(suffix=".xml", prefix="adsmon-planet-")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


@contextlib.contextmanager
def _quiet_fd():
    """JSBSim prints its banner, from C++ on file descriptor 1 or through Python's stdout: silence both."""
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def simulate(spec: FlightSpec) -> SimulatedFlight:
    """Fly ``spec`` in JSBSim and return the truth at every step.

    Raises
    ------
    SimulationError
        Unknown aircraft, or JSBSim cannot trim it at the requested condition.
    """
    with _quiet_fd():
        import jsbsim

    if spec.aircraft not in AIRCRAFT:
        raise SimulationError(f"unknown aircraft '{spec.aircraft}' ({', '.join(AIRCRAFT)})")
    alt0, tas0, elev_size, ail_size = AIRCRAFT[spec.aircraft]
    takeoff = spec.manoeuvre == "takeoff"
    if takeoff and spec.aircraft not in TAKEOFF:
        raise SimulationError(f"no take-off for {spec.aircraft} (only {', '.join(TAKEOFF)})")
    if takeoff:
        alt0 = 0.0
    altitude = spec.altitude_m if spec.altitude_m is not None else alt0
    tas = spec.tas_m_s if spec.tas_m_s is not None else tas0
    g = float(normal_gravity(math.radians(spec.latitude_deg), altitude))
    flat = spec.earth == "flat"
    planet = _planet_file(g, altitude) if flat else None
    try:
        with _quiet_fd():
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            if flat:
                fdm.load_planet(planet, False)
                fdm["simulation/gravity-model"] = 0
            else:
                fdm["simulation/gravity-model"] = 1  # WGS-84 with J2: JSBSim's default planet
            if not fdm.load_model(spec.aircraft):
                raise SimulationError(f"JSBSim cannot load aircraft '{spec.aircraft}'")
    finally:
        if planet is not None:
            os.unlink(planet)
    if spec.turbulence_seed:
        fdm["simulation/randomseed"] = spec.turbulence_seed
    fdm.set_dt(1.0 / spec.rate_hz)
    fdm["ic/lat-geod-deg"] = spec.latitude_deg
    fdm["ic/long-gc-deg"] = spec.longitude_deg
    fdm["ic/psi-true-deg"] = spec.heading_deg
    if takeoff:
        # Standing on the runway (the gear settles within a second), engine running, brakes on.
        fdm["ic/terrain-elevation-ft"] = altitude / FT
        fdm["ic/h-sl-ft"] = altitude / FT + 3.5
        fdm["ic/vc-kts"] = 0.0
        fdm.run_ic()
        fdm["propulsion/magneto_cmd"] = 3
        fdm["propulsion/starter_cmd"] = 1
        fdm["propulsion/set-running"] = -1
        fdm["fcs/mixture-cmd-norm"] = 1.0
        fdm["fcs/throttle-cmd-norm"] = 0.0
        fdm["fcs/elevator-cmd-norm"] = 0.0
    else:
        fdm["ic/h-sl-ft"] = altitude / FT
        fdm["ic/vt-kts"] = tas / KT
        fdm["ic/gamma-deg"] = 0.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        try:
            fdm["simulation/do_simple_trim"] = 1
        except Exception as exc:  # noqa: BLE001 - jsbsim raises its own TrimFailureError
            raise SimulationError(
                f"JSBSim cannot trim {spec.aircraft} at {altitude:.0f} m, {tas:.0f} m/s: {exc}"
            ) from None
    # Wind and turbulence come on after the trim (the trim is for still air).
    fdm["atmosphere/wind-north-fps"] = spec.wind_north_m_s / FT
    fdm["atmosphere/wind-east-fps"] = spec.wind_east_m_s / FT
    if spec.turbulence != "none":
        fdm["atmosphere/turb-type"] = 3
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_ft_sec"] = (
            TURBULENCE_WIND_20FT_KT[spec.turbulence] * KT / FT
        )
        fdm["atmosphere/turbulence/milspec/severity"] = TURBULENCE[spec.turbulence]
    wind0 = np.array([spec.wind_north_m_s, spec.wind_east_m_s, 0.0])
    gust = np.array([spec.gust_north_m_s, spec.gust_east_m_s, spec.gust_down_m_s])
    elevator0 = fdm["fcs/elevator-cmd-norm"]
    throttle0 = fdm["fcs/throttle-cmd-norm"]
    n = int(round(spec.seconds * spec.rate_hz))
    names = (
        "velocities/vt-fps",
        "aero/alpha-rad",
        "aero/beta-rad",
        "attitude/phi-rad",
        "attitude/theta-rad",
        "attitude/psi-rad",
        "forces/fbx-total-lbs",
        "forces/fby-total-lbs",
        "forces/fbz-total-lbs",
        "inertia/mass-slugs",
        # A gyro measures inertial rates: on the rotating Earth they are not the Earth-relative p, q, r.
        "velocities/p-rad_sec" if flat else "velocities/pi-rad_sec",
        "velocities/q-rad_sec" if flat else "velocities/qi-rad_sec",
        "velocities/r-rad_sec" if flat else "velocities/ri-rad_sec",
        "position/lat-geod-rad",
        "position/long-gc-rad",
        "position/h-sl-ft",
        "velocities/v-north-fps",
        "velocities/v-east-fps",
        "velocities/v-down-fps",
        "atmosphere/P-psf",
        "atmosphere/T-R",
        "velocities/ve-fps",
    )
    props = [fdm.get_property_manager().get_node(name, False) for name in names]
    rows = np.empty((n, len(names)))
    t = np.empty(n)
    wind = np.empty((n, 3))
    wow = [fdm.get_property_manager().get_node(f"gear/unit[{i}]/WOW", False) for i in range(3)]
    wow = [node for node in wow if node is not None]
    on_ground = np.zeros(n, dtype=bool)
    start = spec.manoeuvre_at_s
    de, da = elev_size * spec.amplitude, ail_size * spec.amplitude
    steer = _steer_takeoff if takeoff else _steer
    settle_s = spec.settle_s + (2.0 if takeoff else 0.0)  # the gear settles before t = 0
    for k in range(int(round(settle_s * spec.rate_hz))):
        steer(fdm, "cruise", -1.0, elevator0, throttle0, de, da, spec.amplitude)
        if not fdm.run():
            raise SimulationError(f"JSBSim stopped while settling, {k / spec.rate_hz:.2f} s in")
    for k in range(n):
        tk = k / spec.rate_hz
        wind[k] = wind0
        if spec.gust_at_s is not None:
            wind[k] = wind0 + gust * float(np.clip((tk - spec.gust_at_s) / spec.gust_rise_s, 0.0, 1.0))
            fdm["atmosphere/wind-north-fps"] = wind[k, 0] / FT
            fdm["atmosphere/wind-east-fps"] = wind[k, 1] / FT
            fdm["atmosphere/wind-down-fps"] = wind[k, 2] / FT
        steer(fdm, spec.manoeuvre, tk - start, elevator0, throttle0, de, da, spec.amplitude)
        if not fdm.run():
            raise SimulationError(f"JSBSim stopped at t = {tk:.2f} s")
        t[k] = fdm.get_sim_time()
        rows[k] = [p.get_double_value() for p in props]
        on_ground[k] = any(node.get_double_value() > 0.5 for node in wow)
    vt, alpha, beta, phi, theta, psi, fx, fy, fz, mass, p, q, r, lat, lon, h, vn, ve, vd, p_psf, t_r, veas = (
        rows.T
    )
    state = np.stack([vt * FT, alpha, beta, phi, theta], axis=1)
    imu = np.stack([fx / mass * FT, fy / mass * FT, fz / mass * FT, p, q, r], axis=1)
    if not takeoff and (np.any(state[:, 0] < 5.0) or np.any(h * FT < 10.0)):
        raise SimulationError(f"{spec.aircraft} left the flight envelope in the '{spec.manoeuvre}' manoeuvre")
    return SimulatedFlight(
        spec=spec,
        t=t - t[0] + 1.0 / spec.rate_hz,
        state=state,
        psi=psi,
        imu=imu,
        latitude=np.full(n, math.radians(spec.latitude_deg)) if flat else lat,
        longitude=np.full(n, math.radians(spec.longitude_deg)) if flat else lon,
        altitude=h * FT,
        ground_velocity=np.stack([vn, ve, vd], axis=1) * FT,
        pressure=p_psf * 47.880259,
        temperature=t_r * 5.0 / 9.0,
        eas=veas * FT,
        gravity=g,
        wind=wind,
        on_ground=on_ground,
    )


def _steer(
    fdm,
    manoeuvre: str,
    tm: float,
    elevator0: float,
    throttle0: float,
    de: float,
    da: float,
    amplitude: float = 1.0,
) -> None:
    """A wings leveller (bank hold in the turn), open-loop doublets, altitude hold in the turn."""
    elevator, throttle = elevator0, throttle0
    bank = math.radians(min(25.0 * amplitude, 45.0)) if manoeuvre == "turn" and 0 <= tm < 40 else 0.0
    aileron = float(
        np.clip(2.0 * (bank - fdm["attitude/phi-rad"]) - 1.0 * fdm["velocities/p-rad_sec"], -0.5, 0.5)
    )
    if tm >= 0:
        if manoeuvre == "pitch":
            # Severe pitch-up then pitch-down (the paper's Fig. 8), then back to trim.
            elevator += -de if tm < 3 else de if tm < 6 else 0.0
        elif manoeuvre == "roll-doublet":
            aileron = da if tm < 2 else -da if tm < 4 else aileron
        elif manoeuvre == "turn":
            climb_fps = -fdm["velocities/v-down-fps"]
            elevator += float(np.clip(0.005 * climb_fps, -0.2, 0.2)) - (0.03 if bank > 0 else 0.0)
        elif manoeuvre == "climb":
            throttle = min(1.0, throttle0 + 0.3 * amplitude)
            elevator -= 0.4 * de
    fdm["fcs/elevator-cmd-norm"] = elevator
    fdm["fcs/aileron-cmd-norm"] = aileron
    fdm["fcs/throttle-cmd-norm[0]"] = throttle
    for i in range(1, 4):
        with contextlib.suppress(Exception):
            fdm[f"fcs/throttle-cmd-norm[{i}]"] = throttle


def _steer_takeoff(
    fdm,
    manoeuvre: str,
    tm: float,
    elevator0: float,
    throttle0: float,
    de: float,
    da: float,
    amplitude: float = 1.0,
) -> None:
    """Brakes until tm = 0; then full throttle, rudder on the runway heading, rotation at the
    aircraft's speed and a pitch hold for the climb, wings level."""
    rotate_kt, pitch_deg = TAKEOFF[fdm.get_model_name()] if fdm.get_model_name() in TAKEOFF else (55.0, 8.0)
    rolling = tm >= 0
    brake = 0.0 if rolling else 1.0
    fdm["fcs/left-brake-cmd-norm"] = brake
    fdm["fcs/right-brake-cmd-norm"] = brake
    fdm["fcs/throttle-cmd-norm[0]"] = 1.0 if rolling else 0.0
    theta, q = fdm["attitude/theta-rad"], fdm["velocities/q-rad_sec"]
    elevator = 0.0
    if rolling and fdm["velocities/vc-kts"] > rotate_kt:
        elevator = -0.25
    if fdm["position/h-agl-ft"] > 50.0:
        elevator = float(np.clip(-0.1 + 1.5 * (theta - math.radians(pitch_deg)) + 0.5 * q, -0.5, 0.5))
    fdm["fcs/elevator-cmd-norm"] = elevator
    fdm["fcs/aileron-cmd-norm"] = float(
        np.clip(-2.0 * fdm["attitude/phi-rad"] - fdm["velocities/p-rad_sec"], -0.5, 0.5)
    )
    heading_error = math.remainder(fdm["attitude/psi-rad"] - fdm["ic/psi-true-rad"], 2 * math.pi)
    fdm["fcs/rudder-cmd-norm"] = float(np.clip(3.0 * heading_error + fdm["velocities/r-rad_sec"], -1, 1))


def _cache_key(spec: FlightSpec) -> str:
    """File name of a flight in the cache: its parameters and the JSBSim version, hashed."""
    import jsbsim

    text = json.dumps([dataclasses.asdict(spec), jsbsim.__version__, CACHE_FORMAT], sort_keys=True)
    return f"{spec.aircraft}-{spec.manoeuvre}-{hashlib.sha1(text.encode()).hexdigest()[:16]}.npz"


#: Bump when SimulatedFlight or the simulation changes, so that old cache files are not reused.
CACHE_FORMAT = 3


def simulate_cached(spec: FlightSpec, cache_dir: str | Path | None) -> SimulatedFlight:
    """:func:`simulate`, kept in ``cache_dir`` by the flight's parameters (None: no cache).

    A flight is a pure function of its spec (JSBSim is deterministic, its turbulence too), so a
    cached file stands for a new simulation. The file is written atomically (parallel workers).
    """
    if cache_dir is None:
        return simulate(spec)
    path = Path(cache_dir) / _cache_key(spec)
    if path.exists():
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        return SimulatedFlight(spec=spec, gravity=float(arrays.pop("gravity")), **arrays)
    flight = simulate(spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f.name: getattr(flight, f.name) for f in dataclasses.fields(flight) if f.name != "spec"}
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return flight
