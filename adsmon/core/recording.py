"""What a source read, before it becomes engine steps: named, time-stamped channels in SI units.

Sources (tlog, dataflash, ULog, live links) and their adapters fill a :class:`ChannelCollector`;
:func:`adsmon.core.assemble.assemble` turns the resulting :class:`Recording` into a
:class:`~adsmon.core.types.StepBatch`. Channel kinds and their values (all SI, body FRD):

========== ======================================= ==========================================
kind       values                                   examples
========== ======================================= ==========================================
imu        Ax, Ay, Az (m/s^2), p, q, r (rad/s)      HIGHRES_IMU[0], RAW_IMU[0], IMU[1], sensor_combined
attitude   phi, theta, psi (rad; psi NaN: none)     ATTITUDE, ATT, vehicle_attitude
tas        true airspeed (m/s)                      NAMED_VALUE_FLOAT TAS2, airspeed[0]
eas        indicated/equivalent airspeed (m/s)      VFR_HUD, AIRSPEED[1], ARSP[0]
alpha      angle of attack (rad)                    NAMED_VALUE_FLOAT AOA1, AOA_SSA, AOA
beta       sideslip (rad)                           NAMED_VALUE_FLOAT SSA3, AOA_SSA, AOA
pressure   static pressure (Pa), temperature (K)    SCALED_PRESSURE, BARO[0], vehicle_air_data
eas2tas    EAS to TAS ratio                         AIRSPEED_AUTOCAL, CTUN
position   latitude (rad), altitude (m)             GLOBAL_POSITION_INT, POS, GPS_RAW_INT
velocity   ground velocity north, east, down (m/s)  GLOBAL_POSITION_INT, vehicle_local_position
landed     1 on the ground, 0 not (the source's own) EXTENDED_SYS_STATE, vehicle_land_detected, STAT
min_airspeed  the autopilot's minimum airspeed (m/s) AIRSPEED_MIN, ARSPD_FBW_MIN, FW_AIRSPD_MIN
parameter  a logged parameter's value (label: name) PARAM_VALUE, PARM, ULog parameters
========== ======================================= ==========================================

``priority`` ranks channels of one kind: 0 the project's triplex convention (NAMED_VALUE_FLOAT
TASn/AOAn/SSAn), 1 one physical sensor (AIRSPEED id, ARSP instance, ULog airspeed instance),
2 a consolidated or estimated value (VFR_HUD, AOA_SSA, airspeed_validated). The assembler uses the
best priority present for each variable that is a sensor: a channel the source knows to be an
autopilot's estimate carries the reason in ``estimate`` and is not a probe (see ``assemble``).

A vehicle that reboots inside one log starts a new boot *session* (``Channel.session``, from 0):
its clock starts again, so sessions are analysed apart (:meth:`Recording.sessions`), never spliced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

KINDS = (
    "imu",
    "attitude",
    "tas",
    "eas",
    "alpha",
    "beta",
    "pressure",
    "eas2tas",
    "position",
    "velocity",
    "landed",
    "min_airspeed",
    "parameter",
)
WIDTH = {"imu": 6, "attitude": 3, "pressure": 2, "position": 2, "velocity": 3}
#: Kinds that describe the vehicle rather than measure the flight (no rate, no steps).
SETTING_KINDS = ("min_airspeed", "parameter")
#: Why a channel is not a probe when an adapter only knows that it is an estimate.
ESTIMATE = "the autopilot's estimate, not a sensor"


@dataclass
class Channel:
    """One time series from one origin.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    label : str
        Where the data came from (message and instance), as a user would name it.
    t : ndarray, shape (n,)
        Source clock, s.
    values : ndarray, shape (n, k)
    priority : int
    estimate : str
        Why the values are an autopilot's estimate and not a sensor (ArduPilot AOA/SSA, an
        airspeed with no sensor configured), empty for a sensor.
    session : int
        Boot session of the vehicle, from 0 (a reboot inside the log starts the next one).
    """

    kind: str
    label: str
    t: np.ndarray
    values: np.ndarray
    priority: int = 1
    estimate: str = ""
    session: int = 0

    def __len__(self) -> int:
        return len(self.t)

    @property
    def estimated(self) -> bool:
        """True when the channel is an estimate, not a sensor."""
        return bool(self.estimate)


@dataclass
class Recording:
    """Everything a source read.

    Attributes
    ----------
    source : str
        Path or connection string.
    format : str
        ``tlog``, ``dataflash``, ``ulog`` or ``live``.
    channels : list of Channel
    counts : dict
        Source-level counts (messages read, bad data, other systems, ...).
    notes : list of str
        Facts a user should know (clock used, corrupt bytes skipped, ...).
    message_counts : dict
        Messages read per type (for ``adsmon inspect``).
    system_id : int or None
        The MAVLink system id of the vehicle whose messages were read (a MAVLink stream), else None.
    """

    source: str
    format: str
    channels: list[Channel]
    counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    message_counts: dict[str, int] = field(default_factory=dict)
    system_id: int | None = None

    def of_kind(self, kind: str) -> list[Channel]:
        """Channels of one kind, best priority first, then in the order they were first seen.

        Settings (``min_airspeed``, ``parameter``) count even without a time (a parameter sent
        before the first boot time).
        """
        found = [
            c
            for c in self.channels
            if c.kind == kind and (kind in SETTING_KINDS or np.isfinite(c.t).any()) and len(c)
        ]
        return sorted(found, key=lambda c: c.priority)

    @property
    def parameters(self) -> dict[str, float]:
        """The vehicle's logged parameters, name -> latest value (PARAM_VALUE, PARM, ULog)."""
        return {c.label: float(c.values[-1, 0]) for c in self.channels if c.kind == "parameter" and len(c)}

    @property
    def session_count(self) -> int:
        """Boot sessions in the recording (1 unless the vehicle rebooted inside the log)."""
        return 1 + max((c.session for c in self.channels), default=0)

    def sessions(self) -> list[Recording]:
        """One recording per boot session, in order (``[self]`` for a single session).

        A session keeps the settings (parameters, minimum airspeed) of the earlier ones that it did
        not send again (a ground station often downloads them once, at the first connection).
        Source counts and notes are the file's and stay with each session.
        """
        n = self.session_count
        if n == 1:
            return [self]
        out = []
        for s in range(n):
            mine = [c for c in self.channels if c.session == s]
            named = {(c.kind, c.label) for c in mine if c.kind in SETTING_KINDS}
            earlier: dict[tuple[str, str], Channel] = {}
            for c in self.channels:
                key = (c.kind, c.label)
                if c.session < s and c.kind in SETTING_KINDS and key not in named:
                    earlier[key] = c  # the latest earlier session wins
            out.append(
                Recording(
                    self.source,
                    self.format,
                    mine + list(earlier.values()),
                    self.counts,
                    self.notes,
                    self.message_counts,
                )
            )
        return out


class ChannelCollector:
    """Accumulates samples per channel (cheap appends), then builds numpy arrays once.

    Adapters also tell it which channels are not sensors (:meth:`not_a_probe`, which may come
    before or after the channel's samples, and be withdrawn) and when the vehicle rebooted
    (:meth:`new_session`). :class:`~adsmon.core.stream.StreamingAssembler` offers the same calls.
    """

    def __init__(self) -> None:
        self._data: dict[tuple[str, str, int], tuple[list[float], list]] = {}
        # Samples appended in bulk (:meth:`extend`), per channel: ``(t, values)`` arrays, in order.
        self._chunks: dict[tuple[str, str, int], list[tuple[np.ndarray, np.ndarray]]] = {}
        self._meta: dict[tuple[str, str, int], int] = {}
        self._estimates: dict[tuple[str, str], str] = {}
        self.session = 0

    def add(
        self, kind: str, label: str, t: float, values, priority: int = 1, estimated: bool = False
    ) -> None:
        """Append one sample (``values`` a number or a tuple, SI units)."""
        key = (kind, label, self.session)
        entry = self._data.get(key)
        if entry is None:
            entry = self._new_channel(key, priority, estimated)
        entry[0].append(t)
        entry[1].append(values)

    def _new_channel(self, key: tuple[str, str, int], priority: int, estimated: bool) -> tuple[list, list]:
        """A channel ``(kind, label, session)`` with no samples yet: its ``(times, values)`` lists."""
        entry = self._data[key] = ([], [])
        self._meta[key] = priority
        if estimated and key[:2] not in self._estimates:
            self._estimates[key[:2]] = ESTIMATE
        return entry

    def appenders(self, kind: str, label: str, priority: int = 1, estimated: bool = False):
        """``(append_t, append_values)`` of one channel, for adapters that feed it in a hot loop.

        Valid until the next :meth:`new_session`.
        """
        key = (kind, label, self.session)
        entry = self._data.get(key)
        if entry is None:
            entry = self._new_channel(key, priority, estimated)
        return entry[0].append, entry[1].append

    def extend(
        self,
        kind: str,
        label: str,
        t,
        values,
        priority: int = 1,
        estimated: bool = False,
        session: int | None = None,
    ) -> None:
        """Append many samples of one channel at once, after those it has.

        Parameters
        ----------
        t : array_like, shape (n,)
            Source clock, s.
        values : array_like, shape (n,) or (n, k)
            SI units, ``k`` the kind's width.
        session : int, optional
            The boot session the samples belong to (default: the current one).
        """
        key = (kind, label, self.session if session is None else session)
        width = WIDTH.get(kind, 1)
        t = np.asarray(t, dtype=float)
        values = np.asarray(values, dtype=float).reshape(len(t), width)
        entry = self._data.get(key)
        if entry is None:
            entry = self._new_channel(key, priority, estimated)
        chunks = self._chunks.setdefault(key, [])
        if entry[0]:
            # Samples added one by one before these: they come first (cleared in place, so that
            # the channel's appenders stay valid).
            chunks.append(_as_arrays(entry[0], entry[1], width))
            entry[0].clear()
            entry[1].clear()
        chunks.append((t, values))

    def not_a_probe(self, kind: str, label: str, reason: str | None) -> None:
        """Say why channel ``(kind, label)`` is an estimate, not a sensor (None: it is a sensor)."""
        if reason:
            self._estimates[(kind, label)] = reason
        else:
            self._estimates.pop((kind, label), None)

    def new_session(self) -> None:
        """The vehicle rebooted: samples from now on belong to the next boot session."""
        self.session += 1

    def first_and_last(self, kind: str) -> tuple[float, float] | None:
        """Earliest and latest finite time of any channel of ``kind`` (None if there is none)."""
        times = []
        for key, (ts, _) in self._data.items():
            if key[0] != kind:
                continue
            chunks = [c[0] for c in self._chunks.get(key, ()) if len(c[0])]
            first = chunks[0][0] if chunks else ts[0] if ts else math.nan
            last = ts[-1] if ts else chunks[-1][-1] if chunks else math.nan
            times.extend(float(t) for t in (first, last) if t == t)
        return (min(times), max(times)) if times else None

    def channels(self) -> list[Channel]:
        """The collected channels, in the order their first sample arrived."""
        out = []
        for (kind, label, session), (ts, vs) in self._data.items():
            width = WIDTH.get(kind, 1)
            chunks = self._chunks.get((kind, label, session))
            if chunks:
                if ts:
                    chunks = [*chunks, _as_arrays(ts, vs, width)]
                ts = np.concatenate([c[0] for c in chunks])
                values = np.concatenate([c[1] for c in chunks])
            else:
                values = np.asarray(vs, dtype=float).reshape(len(ts), width)
            priority = self._meta[(kind, label, session)]
            estimate = self._estimates.get((kind, label), "")
            out.append(Channel(kind, label, np.asarray(ts, dtype=float), values, priority, estimate, session))
        return out


def _as_arrays(ts: list, vs: list, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Samples added one by one as ``(t, values)`` arrays, shapes (n,) and (n, width)."""
    return np.asarray(ts, dtype=float), np.asarray(vs, dtype=float).reshape(len(ts), width)
