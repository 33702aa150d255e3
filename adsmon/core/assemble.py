"""From a :class:`~adsmon.core.recording.Recording` to engine steps: choose, convert, align, count.

- One step per sample of the chosen IMU (configurable by label; default the first IMU seen).
- Probes per variable: the channels of the best priority present (see ``recording``); true
  airspeed from ``tas`` channels, else from ``eas`` channels converted with, in this order, the
  autopilot's own EAS2TAS, the logged static pressure and temperature, the ISA at the logged
  altitude, or the ISA at sea level (the choice is reported).
- Each channel is sorted by time (out-of-order storage, as in some ULog files); in MAVLink streams
  only within ``reorder_tolerance_s``, later messages being counted and dropped; a repeated time
  stamp is dropped and counted.
- An air-data or attitude sample is attached to the first IMU step at or after it, if that step is
  at most ``max_age_s`` later; the rest are counted as dropped, by reason.
- Gravity per step: WGS-84 normal gravity at the logged position, else the configured default.
- A channel the source marks as an estimate (``Channel.estimate``: ArduPilot's AOA/SSA, an
  airspeed with no sensor behind it) is never a probe: it is left out of the layout and named in
  ``Assembly.not_probes`` with the reason; the next priority of sensors is used instead, if any.
- The source's landed state is held at each step (``StepBatch.landed``); the autopilot's minimum
  airspeed parameter, where logged, is ``Assembly.min_airspeed_m_s``.
- A recording of several boot sessions (a reboot inside the log) is assembled one session at a
  time (:func:`assemble_sessions`); :func:`assemble` takes the first one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import MONITORED, EngineConfig
from .gravity import normal_gravity
from .recording import SETTING_KINDS, Channel, Recording
from .types import ProbeLayout, StepBatch

#: ISA sea-level density (kg/m^3), gas constant of air (J/(kg K)), troposphere lapse rate (K/m).
RHO0 = 1.225
R_AIR = 287.05287
LAPSE = 0.0065
T0 = 288.15
P0 = 101325.0
SAME_INSTANT_S = 1e-6


class NotMonitorableError(ValueError):
    """The recording lacks what the engine needs (the message says what is missing)."""


@dataclass(frozen=True)
class AssemblyOptions:
    """Choices a user can make about which data to use.

    Attributes
    ----------
    imu : str or None
        Label of the IMU channel to use (``RAW_IMU[0]``, ``IMU[1]``, ``sensor_combined``); None: the first.
    max_age_s : float
        Longest wait from an air-data/attitude sample to the IMU step that uses it.
    eas_to_tas : str
        ``auto``, ``e2t``, ``pressure``, ``isa`` or ``none`` (take EAS as TAS).
    reorder_tolerance_s : float
        Streams (tlog, live): a message at most this far behind the newest one is put back in
        order; one further behind (a vehicle reboot, a replayed burst) is counted and dropped.
        Files whose topics are stored in independent chunks (ULog, dataflash) are sorted whole.
    velocity_max_age_s : float
        A GPS ground velocity is held for the steps after it for at most this long (s).
    """

    imu: str | None = None
    max_age_s: float = 0.5
    eas_to_tas: str = "auto"
    reorder_tolerance_s: float = 1.0
    velocity_max_age_s: float = 1.0


@dataclass(frozen=True)
class AssemblyPlan:
    """The choices of an assembly, to apply the same ones to a live stream (see :mod:`.stream`).

    ``probes`` lists ``(kind, label)`` per probe column; ``conversion`` is the EAS-to-TAS method
    and ``conversion_label`` its source channel; ``start`` holds the first value of each held
    channel (``eas2tas``, ``pressure``, ``position``), used before the stream brings its own.
    """

    imu: str
    attitude: str
    probes: tuple[tuple[str, str], ...]
    conversion: str
    conversion_label: str | None
    position_label: str | None
    start: dict
    max_age_s: float
    gravity_default: float
    velocity_label: str | None = None
    min_airspeed_m_s: float | None = None
    min_airspeed_label: str | None = None
    not_probes: dict[str, str] = field(default_factory=dict)
    velocity_max_age_s: float = 1.0
    landed_label: str | None = None


@dataclass
class Assembly:
    """Engine-ready steps and what was chosen to make them.

    ``min_airspeed_m_s`` is the airspeed below which the vehicle is not flying, from the log's own
    parameters where present (``min_airspeed_label`` names it, e.g. ``ARSPD_FBW_MIN``), else None
    (the engine's default applies). ``not_probes`` maps a channel that looks like air data but is
    not a sensor (an autopilot's estimate) to the reason it was not monitored. ``landed_label``
    names the landed-state channel held into ``batch.landed`` (None: the source has none).
    ``session`` is the boot session (from 0) and ``sessions`` how many the recording holds.
    """

    batch: StepBatch
    layout: ProbeLayout
    probe_labels: dict[str, list[str]]
    imu_label: str
    attitude_label: str
    airspeed_conversion: str
    counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    unused_channels: list[str] = field(default_factory=list)
    plan: AssemblyPlan | None = None
    velocity_label: str | None = None
    min_airspeed_m_s: float | None = None
    min_airspeed_label: str | None = None
    not_probes: dict[str, str] = field(default_factory=dict)
    landed_label: str | None = None
    session: int = 0
    sessions: int = 1


def isa_troposphere(altitude_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ISA static pressure (Pa) and temperature (K), the troposphere's formula (held above 11 km)."""
    h = np.minimum(np.asarray(altitude_m, dtype=float), 11000.0)
    temp = T0 - LAPSE * h
    return P0 * (temp / T0) ** 5.25588, temp


def isa_density(altitude_m: np.ndarray) -> np.ndarray:
    """ISA density (kg/m^3) in the troposphere (and an isothermal layer above 11 km)."""
    p, temp = isa_troposphere(altitude_m)
    rho = p / (R_AIR * temp)
    above = np.asarray(altitude_m, dtype=float) - 11000.0
    return np.where(above > 0, rho * np.exp(-np.maximum(above, 0) / 6341.6), rho)


def hold(t_src: np.ndarray, v_src: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Zero-order hold: the latest source value at or before each query time (the first before it)."""
    idx = np.searchsorted(t_src, t_query, side="right") - 1
    return v_src[np.clip(idx, 0, len(t_src) - 1)]


def held_velocity(t_src: np.ndarray, v_src: np.ndarray, t_steps: np.ndarray, max_age_s: float) -> np.ndarray:
    """The latest ground velocity at or before each step (the step's own instant included), NaN
    where there is none or it is older than ``max_age_s``; shape (n, 3)."""
    idx = np.searchsorted(t_src, t_steps + SAME_INSTANT_S, side="right") - 1
    out = np.full((len(t_steps), 3), np.nan)
    ok = idx >= 0
    ok[ok] = t_steps[ok] - t_src[idx[ok]] <= max_age_s
    out[ok] = v_src[idx[ok]]
    return out


def held_landed(t_src: np.ndarray, on_ground: np.ndarray, t_steps: np.ndarray) -> np.ndarray:
    """The latest landed state at or before each step (its own instant included); False before
    the first one. ``t_src`` sorted, ``on_ground`` 1 on the ground; shape (n,) of bool."""
    idx = np.searchsorted(t_src, t_steps + SAME_INSTANT_S, side="right") - 1
    out = np.zeros(len(t_steps), dtype=bool)
    ok = idx >= 0
    out[ok] = on_ground[idx[ok]] > 0.5
    return out


def _state_samples(channel: Channel) -> tuple[np.ndarray, np.ndarray]:
    """A state channel's samples in time order, the last of each repeated time kept (a state is
    superseded, not dropped: the newest message of an instant is the state)."""
    finite = np.isfinite(channel.t)
    t, v = channel.t[finite], channel.values[finite, 0]
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    keep = np.ones(len(t), dtype=bool)
    keep[:-1] = np.diff(t) > 0
    return t[keep], v[keep]


def choose_probes(rec: Recording, variable: str) -> tuple[list[Channel], bool, dict[str, str]]:
    """The channels monitored as probes of ``variable``, whether they are EAS, and the estimates.

    The best priority present among sensors wins (true airspeed before EAS for ``tas``); a
    channel marked as an estimate is skipped and returned in the third value (label -> reason)
    when it was among the candidates considered.
    """
    kinds = (("tas", False), ("eas", True)) if variable == "tas" else ((variable, False),)
    not_probes: dict[str, str] = {}
    for kind, converted in kinds:
        candidates = rec.of_kind(kind)
        for priority in sorted({c.priority for c in candidates}):
            tier = [c for c in candidates if c.priority == priority]
            for c in tier:
                if c.estimated:
                    not_probes[c.label] = c.estimate
            sensors = [c for c in tier if not c.estimated]
            if sensors:
                return sensors, converted, not_probes
    return [], False, not_probes


def _clean(channel: Channel, counts: dict[str, int], tolerance_s: float | None) -> Channel:
    """Sorted by time, late (beyond ``tolerance_s``, None: none) and repeated stamps dropped, counted."""
    t, v = channel.t, channel.values
    kind = "air" if channel.kind in ("tas", "eas", "alpha", "beta") else channel.kind
    finite_t = np.isfinite(t)
    if not finite_t.all():
        counts[f"dropped_{kind}_no_time"] = counts.get(f"dropped_{kind}_no_time", 0) + int((~finite_t).sum())
        t, v = t[finite_t], v[finite_t]
    if tolerance_s is not None and len(t):
        late = t < np.maximum.accumulate(t) - tolerance_s
        if late.any():
            key = f"dropped_{kind}_late"
            counts[key] = counts.get(key, 0) + int(late.sum())
            t, v = t[~late], v[~late]
    if np.any(np.diff(t) < 0):
        order = np.argsort(t, kind="stable")
        counts[f"reordered_{kind}"] = counts.get(f"reordered_{kind}", 0) + int(
            np.sum(order != np.arange(len(t)))
        )
        t, v = t[order], v[order]
    keep = np.ones(len(t), dtype=bool)
    keep[1:] = np.diff(t) > 0
    if not keep.all():
        counts[f"dropped_{kind}_repeated_time"] = counts.get(f"dropped_{kind}_repeated_time", 0) + int(
            (~keep).sum()
        )
        t, v = t[keep], v[keep]
    return Channel(channel.kind, channel.label, t, v, channel.priority, channel.estimate, channel.session)


def _attach(
    t_steps: np.ndarray, t_samples: np.ndarray, max_age_s: float, counts: dict[str, int], what: str
) -> tuple[np.ndarray, np.ndarray]:
    """Step index for each sample (first step at or after it) and which samples are used."""
    # A microsecond of slack: the same instant stamped in ms and in us differs by rounding.
    idx = np.searchsorted(t_steps, t_samples - SAME_INSTANT_S, side="left")
    inside = idx < len(t_steps)
    ok = inside.copy()
    ok[inside] = t_steps[idx[inside]] - t_samples[inside] <= max_age_s
    n_after = int((~inside).sum())
    n_stale = int((inside & ~ok).sum())
    # Several samples before one step: the last one is used, the others are superseded.
    used = ok.copy()
    sel = np.flatnonzero(ok)
    if len(sel) > 1:
        later_same = idx[sel][:-1] == idx[sel][1:]
        used[sel[:-1][later_same]] = False
    n_superseded = int(ok.sum() - used.sum())
    for reason, n in (("after_last_imu", n_after), ("no_imu_step", n_stale), ("superseded", n_superseded)):
        if n:
            key = f"dropped_{what}_{reason}"
            counts[key] = counts.get(key, 0) + n
    return idx[used], used


def _conversion(rec: Recording, options: AssemblyOptions) -> tuple[str, Channel | None]:
    order = {"auto": ("e2t", "pressure", "isa"), "e2t": ("e2t",), "pressure": ("pressure",), "isa": ("isa",)}
    if options.eas_to_tas == "none":
        return "none", None
    if options.eas_to_tas not in order:
        raise NotMonitorableError(f"unknown EAS to TAS conversion '{options.eas_to_tas}'")
    for method in order[options.eas_to_tas]:
        kind = {"e2t": "eas2tas", "pressure": "pressure", "isa": "position"}[method]
        found = rec.of_kind(kind)
        if found:
            return method, found[0]
    return "isa-sea-level", None


def eas_to_tas_factor(method: str, held: np.ndarray) -> np.ndarray:
    """TAS / EAS from the held values of the conversion's source channel.

    Parameters
    ----------
    method : str
        ``e2t`` (values: the ratio), ``pressure`` (static pressure Pa, temperature K) or ``isa``
        (latitude rad, altitude m).
    held : ndarray, shape (n, k)

    Returns
    -------
    ndarray, shape (n,)
    """
    if method == "e2t":
        return held[:, 0]
    if method == "pressure":
        return np.sqrt(RHO0 / (held[:, 0] / (R_AIR * held[:, 1])))
    return isa_eas_to_tas(held[:, 1])


def isa_eas_to_tas(altitude_m: np.ndarray) -> np.ndarray:
    """TAS / EAS in the ISA at ``altitude_m``."""
    return np.sqrt(RHO0 / isa_density(altitude_m))


def _eas_to_tas_ratio(method: str, source: Channel | None, t: np.ndarray) -> np.ndarray:
    if source is None:
        return np.ones(len(t))
    return eas_to_tas_factor(method, hold(source.t, source.values, t))


def assemble(
    rec: Recording, config: EngineConfig | None = None, options: AssemblyOptions | None = None
) -> Assembly:
    """Build engine steps from a recording (its first boot session, if the vehicle rebooted:
    see :func:`assemble_sessions` for all of them).

    Raises
    ------
    NotMonitorableError
        No IMU, no attitude or no airspeed in the recording (one line saying what is missing).
    """
    sessions = rec.sessions()
    a = _assemble_one(sessions[0], config, options)
    if len(sessions) > 1:
        a.sessions = len(sessions)
        a.notes.append(
            f"the vehicle rebooted inside the log: {len(sessions)} boot sessions, this is the first"
        )
    return a


def assemble_sessions(
    rec: Recording, config: EngineConfig | None = None, options: AssemblyOptions | None = None
) -> list[Assembly | NotMonitorableError]:
    """One assembly per boot session of the recording, in order (each on its own clock, never
    spliced), or the reason a session cannot be monitored."""
    sessions = rec.sessions()
    out: list[Assembly | NotMonitorableError] = []
    for number, session in enumerate(sessions):
        try:
            a = _assemble_one(session, config, options)
        except NotMonitorableError as exc:
            out.append(exc)
            continue
        a.session, a.sessions = number, len(sessions)
        out.append(a)
    return out


def _assemble_one(rec: Recording, config: EngineConfig | None, options: AssemblyOptions | None) -> Assembly:
    config = config or EngineConfig()
    options = options or AssemblyOptions()
    tolerance = options.reorder_tolerance_s if rec.format in ("tlog", "live") else None
    counts: dict[str, int] = {}
    notes: list[str] = []
    imus = rec.of_kind("imu")
    if not imus:
        raise NotMonitorableError(
            f"{rec.source}: no IMU data (RAW_IMU, SCALED_IMU*, HIGHRES_IMU, IMU, sensor_combined)"
        )
    imus_in_order = [c for c in rec.channels if c.kind == "imu" and np.isfinite(c.t).any()]
    if options.imu is not None:
        chosen = [c for c in imus if c.label == options.imu]
        if not chosen:
            have = ", ".join(c.label for c in imus)
            raise NotMonitorableError(f"{rec.source}: no IMU '{options.imu}' (the log has: {have})")
        imu = chosen[0]
    else:
        imu = imus_in_order[0]
    imu = _clean(imu, counts, tolerance)
    attitudes = rec.of_kind("attitude")
    if not attitudes:
        raise NotMonitorableError(f"{rec.source}: no attitude data (ATTITUDE, ATT, vehicle_attitude)")
    counts["attitude"] = len(attitudes[0])
    attitude = _clean(attitudes[0], counts, tolerance)

    t = imu.t
    n = len(t)
    columns: list[np.ndarray] = []
    fresh_cols: list[np.ndarray] = []
    labels: dict[str, list[str]] = {v: [] for v in MONITORED}
    plan_probes: list[tuple[str, str]] = []
    used_labels = {imu.label, attitude.label}
    method, conv_source = _conversion(rec, options)
    conversion = "not needed (true airspeed logged)"
    not_probes: dict[str, str] = {}
    airspeed_estimates: dict[str, str] = {}
    for variable in MONITORED:
        chosen, converted, skipped = choose_probes(rec, variable)
        if variable == "tas":
            airspeed_estimates = skipped
        for label, reason in skipped.items():
            if label not in not_probes:
                not_probes[label] = reason
                notes.append(f"{label} is not monitored: {reason}")
        for channel in chosen:
            counts["air"] = counts.get("air", 0) + len(channel)
            channel = _clean(channel, counts, tolerance)
            value = channel.values[:, 0]
            if converted:
                value = value * _eas_to_tas_ratio(method, conv_source, channel.t)
                conversion = method + (f" ({conv_source.label})" if conv_source is not None else "")
            idx, used = _attach(t, channel.t, options.max_age_s, counts, "air")
            col = np.full(n, np.nan)
            fresh = np.zeros(n, dtype=bool)
            col[idx] = value[used]
            fresh[idx] = True
            columns.append(col)
            fresh_cols.append(fresh)
            labels[variable].append(channel.label)
            plan_probes.append((channel.kind, channel.label))
            used_labels.add(channel.label)
    if not labels["tas"]:
        estimates = [f"{label}: {why}" for label, why in airspeed_estimates.items()]
        if estimates:
            raise NotMonitorableError(f"{rec.source}: no airspeed sensor ({'; '.join(estimates)})")
        raise NotMonitorableError(
            f"{rec.source}: no airspeed data (VFR_HUD, AIRSPEED, NAMED_VALUE_FLOAT TASn, ARSP, airspeed)"
        )
    if conversion.startswith("isa-sea-level"):
        notes.append("no EAS2TAS, pressure or altitude in the log: EAS taken as TAS at ISA sea level")

    att_idx, att_used = _attach(t, attitude.t, options.max_age_s, counts, "attitude")
    att = np.full((n, 2), np.nan)
    heading = np.full(n, np.nan)
    att_fresh = np.zeros(n, dtype=bool)
    att[att_idx] = attitude.values[att_used, :2]
    heading[att_idx] = attitude.values[att_used, 2]
    att_fresh[att_idx] = True

    positions = rec.of_kind("position")
    if positions:
        pos = _clean(positions[0], counts, tolerance)
        # A position stamped at the step's own instant (to within rounding) counts, as when streaming.
        at = t + SAME_INSTANT_S
        gravity = normal_gravity(hold(pos.t, pos.values[:, 0], at), hold(pos.t, pos.values[:, 1], at))
        used_labels.add(pos.label)
    else:
        gravity = np.full(
            n, float(normal_gravity(np.radians(config.default_latitude_deg), config.default_altitude_m))
        )
        notes.append(
            f"no position in the log: gravity at the default {config.default_latitude_deg} deg, "
            f"{config.default_altitude_m} m"
        )
    if conv_source is not None and conversion != "none":
        used_labels.add(conv_source.label)

    counts["imu"] = n
    layout = ProbeLayout(tuple(len(labels[v]) for v in MONITORED))
    probes = np.stack(columns, axis=1)
    fresh = np.stack(fresh_cols, axis=1)
    velocities = rec.of_kind("velocity")
    velocity = velocity_label = None
    if velocities:
        vel = _clean(velocities[0], counts, tolerance)
        velocity = held_velocity(vel.t, vel.values, t, options.velocity_max_age_s)
        velocity_label = vel.label
        used_labels.add(vel.label)
    landed = landed_label = None
    landed_channels = rec.of_kind("landed")
    if landed_channels:
        landed_label = landed_channels[0].label
        landed = held_landed(*_state_samples(landed_channels[0]), t)
        used_labels.add(landed_label)
    min_airspeed = min_airspeed_label = None
    limits = rec.of_kind("min_airspeed")
    if limits:
        min_airspeed, min_airspeed_label = float(limits[0].values[-1, 0]), limits[0].label
    batch = StepBatch(t, imu.values, att, att_fresh, probes, fresh, gravity, velocity, landed, heading)
    unused = sorted({c.label for c in rec.channels if c.kind not in SETTING_KINDS} - used_labels)
    start = {}
    for kind in ("eas2tas", "pressure", "position"):
        found = rec.of_kind(kind)
        if found:
            first = _clean(found[0], {}, tolerance)
            start[kind] = tuple(first.values[0])
    plan = AssemblyPlan(
        imu=imu.label,
        attitude=attitude.label,
        probes=tuple(plan_probes),
        conversion=method,
        conversion_label=conv_source.label if conv_source is not None else None,
        position_label=positions[0].label if positions else None,
        start=start,
        max_age_s=options.max_age_s,
        gravity_default=float(
            normal_gravity(np.radians(config.default_latitude_deg), config.default_altitude_m)
        ),
        velocity_label=velocity_label,
        min_airspeed_m_s=min_airspeed,
        min_airspeed_label=min_airspeed_label,
        not_probes=dict(not_probes),
        velocity_max_age_s=options.velocity_max_age_s,
        landed_label=landed_label,
    )
    return Assembly(
        batch=batch,
        layout=layout,
        probe_labels=labels,
        imu_label=imu.label,
        attitude_label=attitude.label,
        airspeed_conversion=conversion,
        counts=counts,
        notes=notes,
        unused_channels=unused,
        plan=plan,
        velocity_label=velocity_label,
        min_airspeed_m_s=min_airspeed,
        min_airspeed_label=min_airspeed_label,
        not_probes=not_probes,
        landed_label=landed_label,
    )
