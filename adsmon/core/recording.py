"""What a source read, before it becomes engine steps: named, time-stamped channels in SI units.

Sources (tlog, dataflash, ULog, live links) and their adapters fill a :class:`ChannelCollector`;
:func:`adsmon.core.assemble.assemble` turns the resulting :class:`Recording` into a
:class:`~adsmon.core.types.StepBatch`. Channel kinds and their values (all SI, body FRD):

========== ======================================= ==========================================
kind       values                                   examples
========== ======================================= ==========================================
imu        Ax, Ay, Az (m/s^2), p, q, r (rad/s)      HIGHRES_IMU[0], RAW_IMU[0], IMU[1], sensor_combined
attitude   phi, theta (rad)                         ATTITUDE, ATT, vehicle_attitude
tas        true airspeed (m/s)                      NAMED_VALUE_FLOAT TAS2, airspeed[0]
eas        indicated/equivalent airspeed (m/s)      VFR_HUD, AIRSPEED[1], ARSP[0]
alpha      angle of attack (rad)                    NAMED_VALUE_FLOAT AOA1, AOA_SSA, AOA
beta       sideslip (rad)                           NAMED_VALUE_FLOAT SSA3, AOA_SSA, AOA
pressure   static pressure (Pa), temperature (K)    SCALED_PRESSURE, BARO[0], vehicle_air_data
eas2tas    EAS to TAS ratio                         AIRSPEED_AUTOCAL, CTUN
position   latitude (rad), altitude (m)             GLOBAL_POSITION_INT, POS, GPS_RAW_INT
velocity   ground velocity north, east, down (m/s)  GLOBAL_POSITION_INT, vehicle_local_position
========== ======================================= ==========================================

``priority`` ranks channels of one kind: 0 the project's triplex convention (NAMED_VALUE_FLOAT
TASn/AOAn/SSAn), 1 one physical sensor (AIRSPEED id, ARSP instance, ULog airspeed instance),
2 a consolidated or estimated value (VFR_HUD, AOA_SSA, airspeed_validated). The assembler uses the
best priority present for each variable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KINDS = ("imu", "attitude", "tas", "eas", "alpha", "beta", "pressure", "eas2tas", "position", "velocity")
WIDTH = {"imu": 6, "attitude": 2, "pressure": 2, "position": 2, "velocity": 3}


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
    estimated : bool
        The values are an autopilot's estimate, not a vane (ArduPilot AOA/SSA).
    """

    kind: str
    label: str
    t: np.ndarray
    values: np.ndarray
    priority: int = 1
    estimated: bool = False

    def __len__(self) -> int:
        return len(self.t)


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
    """

    source: str
    format: str
    channels: list[Channel]
    counts: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    message_counts: dict[str, int] = field(default_factory=dict)

    def of_kind(self, kind: str) -> list[Channel]:
        """Channels of one kind, best priority first, then in the order they were first seen."""
        found = [c for c in self.channels if c.kind == kind and np.isfinite(c.t).any()]
        return sorted(found, key=lambda c: c.priority)


class ChannelCollector:
    """Accumulates samples per channel (cheap appends), then builds numpy arrays once."""

    def __init__(self) -> None:
        self._data: dict[tuple[str, str], tuple[list[float], list]] = {}
        self._meta: dict[tuple[str, str], tuple[int, bool]] = {}

    def add(
        self, kind: str, label: str, t: float, values, priority: int = 1, estimated: bool = False
    ) -> None:
        """Append one sample (``values`` a number or a tuple, SI units)."""
        key = (kind, label)
        entry = self._data.get(key)
        if entry is None:
            entry = self._data[key] = ([], [])
            self._meta[key] = (priority, estimated)
        entry[0].append(t)
        entry[1].append(values)

    def appenders(self, kind: str, label: str, priority: int = 1, estimated: bool = False):
        """``(append_t, append_values)`` of one channel, for adapters that feed it in a hot loop."""
        key = (kind, label)
        entry = self._data.get(key)
        if entry is None:
            entry = self._data[key] = ([], [])
            self._meta[key] = (priority, estimated)
        return entry[0].append, entry[1].append

    def first_and_last(self, kind: str) -> tuple[float, float] | None:
        """Earliest and latest finite time of any channel of ``kind`` (None if there is none)."""
        times = [t for (k, _), (ts, _) in self._data.items() if k == kind for t in (ts[0], ts[-1]) if t == t]
        return (min(times), max(times)) if times else None

    def channels(self) -> list[Channel]:
        """The collected channels, in the order their first sample arrived."""
        out = []
        for (kind, label), (ts, vs) in self._data.items():
            width = WIDTH.get(kind, 1)
            values = np.asarray(vs, dtype=float).reshape(len(ts), width)
            priority, estimated = self._meta[(kind, label)]
            out.append(Channel(kind, label, np.asarray(ts, dtype=float), values, priority, estimated))
        return out
