"""Engine configuration: frozen dataclasses with defaults that work on the paper's case.

All values are SI: m/s for ``tas``, rad for ``alpha``/``beta`` and attitude, m/s^2 and rad/s for the
IMU, seconds for times. :func:`config_from_mapping` builds a configuration from a parsed TOML table
and names any unknown or invalid key; reading the file itself is :func:`adsmon.config.load_config`.

Example TOML::

    accel_sigma_m_s2 = 0.02
    [alpha]
    window = 40
    threshold_multiple = 4.0
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

MONITORED = ("tas", "alpha", "beta")


class ConfigError(ValueError):
    """A configuration key is unknown or its value invalid (the message names the key)."""


@dataclass(frozen=True)
class VariableConfig:
    """Monitoring of one variable's probes (equations 27-30).

    Attributes
    ----------
    sigma : float
        Measurement noise standard deviation of each probe (m/s or rad): the diagonal of R.
    window : int
        Number of that probe's samples in the sliding MSE window (eq. 29) ...
    window_s : float
        ... but at most this long (s, 10 by default): a probe read slowly (2.5 Hz telemetry) gets a
        window of fewer samples (at least ``MIN_WINDOW_SAMPLES``), so that a fault is decided within
        seconds. Fitted
        to the probe's rate whenever the windows restart (a new monitored phase, a data gap). 0: always
        ``window`` samples.
    threshold_multiple : float
        Isolation threshold T as a multiple of the theoretical innovation variance diag(V_e), eq. 26.
    threshold_absolute : float or None
        If set, T is this fixed value instead (m^2/s^2 or rad^2).
    hysteresis : float
        An isolated probe is re-admitted once its MSE stays below ``hysteresis * T`` ...
    readmit_hold_s : float
        ... for this many seconds.
    common_mode_limit : float
        A change that every probe of the variable shows while the IMU does not, summed over 20 s,
        beyond which all its probes are isolated as a common-mode error (every pitot iced, a runaway
        of all); m/s: for alpha and beta the wind across the airflow that would explain it (the
        angle times the airspeed), so one limit fits every aircraft. A gust front or turbulence
        comes and goes well within it. Not judged in severe turbulence (where the 1-s sums spread
        beyond 3 m/s a wind swinging one way sums like a runaway). 0: never (also for alpha and
        beta without an airspeed).
    """

    sigma: float
    window: int = 50
    window_s: float = 10.0
    threshold_multiple: float = 3.0
    threshold_absolute: float | None = None
    hysteresis: float = 0.5
    readmit_hold_s: float = 1.0
    common_mode_limit: float = 10.0

    def __post_init__(self) -> None:
        _check(self.sigma > 0 and math.isfinite(self.sigma), "sigma", self.sigma, "must be > 0")
        _check(
            _is_number(self.window) and int(self.window) == self.window and 2 <= self.window <= MAX_WINDOW,
            "window",
            self.window,
            f"must be an integer from 2 to {MAX_WINDOW}",
        )
        _check(self.window_s >= 0 and math.isfinite(self.window_s), "window_s", self.window_s, "must be >= 0")
        _check(self.threshold_multiple > 0, "threshold_multiple", self.threshold_multiple, "must be > 0")
        _check(
            self.threshold_absolute is None or self.threshold_absolute > 0,
            "threshold_absolute",
            self.threshold_absolute,
            "must be > 0",
        )
        _check(0 < self.hysteresis <= 1, "hysteresis", self.hysteresis, "must be in (0, 1]")
        _check(self.readmit_hold_s >= 0, "readmit_hold_s", self.readmit_hold_s, "must be >= 0")
        _check(
            self.common_mode_limit >= 0 and math.isfinite(self.common_mode_limit),
            "common_mode_limit",
            self.common_mode_limit,
            "must be >= 0",
        )


@dataclass(frozen=True)
class EngineConfig:
    """Everything the FDI engine needs besides the data.

    Attributes
    ----------
    tas, alpha, beta : VariableConfig
        Per monitored variable.
    attitude_sigma_rad : float
        Noise of the phi/theta measurements (ATTITUDE), rad.
    accel_sigma_m_s2, gyro_sigma_rad_s : float
        Per-sample IMU noise (the diagonal of Q), as Lu et al. use for this method at 100 Hz.
    initial_sigma : tuple of 5 floats
        Initial state standard deviations (m/s, rad x4): P0 = diag(initial_sigma**2).
    gust_sigma : tuple of 3 floats
        Random walk of V_TAS (m/s per sqrt(s)), alpha and beta (rad per sqrt(s)) added to the
        prediction: what gusts do to the air-relative states that the IMU cannot see. It is the
        starting point of the adaptive process noise (the monitor raises it while the innovations
        say so, and lowers it back); small by default, as the paper's still-air model.
    accel_bias_sigma_m_s2, gyro_bias_sigma_rad_s : float
        Initial uncertainty of the IMU bias states (m/s^2, rad/s).
    accel_bias_walk_m_s2, gyro_bias_walk_rad_s : float
        Random walk of the bias states, per sqrt(s): IMU biases drift slowly (temperature), faster
        changes are not biases.
    phase_hold_s : float
        The monitored phase starts (or stops) once its condition has held this long.
    stuck_after_s : float
        A probe whose reading has not changed at all for this long, while another probe of its
        variable moves, is isolated as stuck (0: never). Sensors quantised coarsely enough to
        repeat their reading for that long in steady flight need a longer time or 0.
    settle_s : float
        After monitoring starts, the filter settles this long (IMU biases and probe noise being
        learnt) before any probe is judged.
    wind_sigma_m_s, ground_velocity_sigma_m_s, wind_initial_sigma_m_s, min_airspeed_m_s : float
        The pitot-only (wind) model, :mod:`adsmon.core.wind`: how fast the wind changes (m/s per
        sqrt(s)), the error of the held GPS ground velocity (m/s), the initial wind uncertainty
        (m/s), and the ground speed below which nothing is monitored (on the ground, hovering; m/s);
        in the five-state model the consolidated airspeed below which nothing is monitored (a log's
        ARSPD_FBW_MIN or FW_AIRSPD_MIN replaces it).
    v_min_m_s : float
        Airspeed floor of the kinematics (no division by zero near V = 0).
    silent_after_s : float
        A probe with no valid reading for this long is isolated (a dropout); re-admitted like any
        other, after a full window of healthy readings and the hold time.
    gap_s : float
        An IMU step longer than this (or a time going back) is a ``data_gap``: the filter restarts.
    lift_alpha : bool
        The five-state model (adaptive) also takes alpha and beta from the accelerometers, through a
        lift and a side-force relation identified in flight while the vanes agree
        (:mod:`adsmon.core.lift`): gusts then reach the model through the IMU, and a pair of vanes
        that does not follow them cannot outvote the one that does. False switches both off.
    default_latitude_deg, default_altitude_m : float
        Where the source gives no position, gravity is WGS-84 normal gravity here.
    """

    tas: VariableConfig = field(default_factory=lambda: VariableConfig(sigma=0.1))
    alpha: VariableConfig = field(default_factory=lambda: VariableConfig(sigma=math.radians(0.1)))
    beta: VariableConfig = field(default_factory=lambda: VariableConfig(sigma=math.radians(0.1)))
    attitude_sigma_rad: float = math.radians(0.1)
    accel_sigma_m_s2: float = 0.01
    gyro_sigma_rad_s: float = math.radians(0.01)
    initial_sigma: tuple[float, float, float, float, float] = (
        2.0,
        math.radians(2.0),
        math.radians(2.0),
        math.radians(2.0),
        math.radians(2.0),
    )
    gust_sigma: tuple[float, float, float] = (0.02, math.radians(0.005), math.radians(0.005))
    accel_bias_sigma_m_s2: float = 0.3
    gyro_bias_sigma_rad_s: float = math.radians(0.5)
    accel_bias_walk_m_s2: float = 0.002
    gyro_bias_walk_rad_s: float = math.radians(0.002)
    phase_hold_s: float = 1.0
    settle_s: float = 10.0
    stuck_after_s: float = 2.0
    wind_sigma_m_s: float = 0.5
    ground_velocity_sigma_m_s: float = 0.8
    wind_initial_sigma_m_s: float = 10.0
    min_airspeed_m_s: float = 5.0
    v_min_m_s: float = 1.0
    gap_s: float = 0.5
    silent_after_s: float = 1.0
    lift_alpha: bool = True
    default_latitude_deg: float = 45.0
    default_altitude_m: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "attitude_sigma_rad",
            "accel_sigma_m_s2",
            "gyro_sigma_rad_s",
            "v_min_m_s",
            "gap_s",
            "silent_after_s",
            "accel_bias_sigma_m_s2",
            "gyro_bias_sigma_rad_s",
            "accel_bias_walk_m_s2",
            "gyro_bias_walk_rad_s",
        ):
            value = getattr(self, name)
            _check(value > 0 and math.isfinite(value), name, value, "must be > 0")
        _check(self.stuck_after_s >= 0, "stuck_after_s", self.stuck_after_s, "must be >= 0")
        _check(self.settle_s >= 0, "settle_s", self.settle_s, "must be >= 0")
        _check(self.phase_hold_s >= 0, "phase_hold_s", self.phase_hold_s, "must be >= 0")
        for name in ("ground_velocity_sigma_m_s", "wind_initial_sigma_m_s"):
            value = getattr(self, name)
            _check(value > 0 and math.isfinite(value), name, value, "must be > 0")
        for name in ("min_airspeed_m_s", "wind_sigma_m_s"):
            value = getattr(self, name)
            _check(value >= 0 and math.isfinite(value), name, value, "must be >= 0")
        _check(
            -500.0 <= self.default_altitude_m <= 50_000.0,
            "default_altitude_m",
            self.default_altitude_m,
            "must be from -500 to 50000 m",
        )
        _check(
            len(self.gust_sigma) == 3 and all(s >= 0 and math.isfinite(s) for s in self.gust_sigma),
            "gust_sigma",
            self.gust_sigma,
            "must be 3 values >= 0",
        )
        _check(
            len(self.initial_sigma) == 5 and all(s > 0 and math.isfinite(s) for s in self.initial_sigma),
            "initial_sigma",
            self.initial_sigma,
            "must be 5 values > 0",
        )
        _check(
            -90 <= self.default_latitude_deg <= 90,
            "default_latitude_deg",
            self.default_latitude_deg,
            "is not a latitude",
        )

    def variable(self, name: str) -> VariableConfig:
        """The :class:`VariableConfig` of ``tas``, ``alpha`` or ``beta``."""
        return getattr(self, name)

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (for the JSON report)."""
        return dataclasses.asdict(self)


def _check(ok: bool, key: str, value: object, why: str) -> None:
    if not ok:
        raise ConfigError(f"invalid value for '{key}': {value!r} {why}")


#: Samples in an MSE window at most: 100 s of a 1 kHz probe (memory and a decision within a flight).
MAX_WINDOW = 100_000


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _typed(key: str, value: object, hint: str) -> object:
    """``value`` as the field's annotated type (float, int, float | None, tuple[float, ...]).

    Checked before the dataclass sees it, so a string or a table where a number belongs is named
    by its key instead of failing inside a comparison.
    """
    hint = hint.replace(" ", "")
    if hint.startswith("tuple["):
        n = hint.count(",") + 1
        if not isinstance(value, list | tuple) or len(value) != n or not all(map(_is_number, value)):
            raise ConfigError(f"invalid value for '{key}': {value!r} must be a list of {n} numbers")
        return tuple(float(v) for v in value)
    if hint in ("float", "float|None"):
        if not _is_number(value) or not math.isfinite(value):
            raise ConfigError(f"invalid value for '{key}': {value!r} must be a number")
        return float(value)
    if hint == "int":
        if not _is_number(value) or not math.isfinite(value) or int(value) != value:
            raise ConfigError(f"invalid value for '{key}': {value!r} must be an integer")
        return int(value)
    if hint in ("bool", "str") and type(value).__name__ != hint:
        raise ConfigError(
            f"invalid value for '{key}': {value!r} must be a {'boolean' if hint == 'bool' else 'string'}"
        )
    return value


def config_from_mapping(table: Mapping[str, Any], base: EngineConfig | None = None) -> EngineConfig:
    """Build an :class:`EngineConfig` from a parsed TOML table, on top of ``base`` (the defaults).

    Raises
    ------
    ConfigError
        On an unknown key or an invalid value, naming the key (``alpha.window``).
    """
    base = base or EngineConfig()
    engine_fields = {f.name: str(f.type) for f in dataclasses.fields(EngineConfig)}
    var_fields = {f.name: str(f.type) for f in dataclasses.fields(VariableConfig)}
    changes: dict[str, Any] = {}
    for key, value in table.items():
        if key not in engine_fields:
            raise ConfigError(f"unknown configuration key '{key}'")
        if key in MONITORED:
            if not isinstance(value, Mapping):
                raise ConfigError(f"invalid value for '{key}': expected a table")
            for sub in value:
                if sub not in var_fields:
                    raise ConfigError(f"unknown configuration key '{key}.{sub}'")
            typed = {sub: _typed(f"{key}.{sub}", v, var_fields[sub]) for sub, v in value.items()}
            try:
                changes[key] = dataclasses.replace(getattr(base, key), **typed)
            except ConfigError as exc:
                raise ConfigError(str(exc).replace("'", f"'{key}.", 1)) from None
            except TypeError as exc:
                raise ConfigError(f"invalid value in '{key}': {exc}") from None
        else:
            changes[key] = _typed(key, value, engine_fields[key])
    try:
        return dataclasses.replace(base, **changes)
    except TypeError as exc:
        raise ConfigError(f"invalid configuration: {exc}") from None
