"""The data the engine consumes and produces, as columnar numpy arrays.

One *step* is one IMU sample. Air data and attitude that arrived since the previous IMU sample are
attached to the step as *fresh* values; a value is used once and never again (no stale updates).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from functools import cached_property
from typing import TypeVar

import numpy as np

from .config import MONITORED

EVENT_KINDS = (
    "isolated",
    "readmitted",
    "variable_lost",
    "variable_restored",
    "data_gap",
    "rejected_input",
    "filter_reset",
    "model_mismatch",
    "model_restored",
    "monitoring_started",
    "monitoring_stopped",
)
#: Event kind -> integer code used by the compiled kernel.
EVENT_CODE = {kind: code for code, kind in enumerate(EVENT_KINDS)}


@dataclass(frozen=True)
class ProbeLayout:
    """How many probes each monitored variable has; probes are columns ordered tas.., alpha.., beta...

    Attributes
    ----------
    counts : tuple of 3 ints
        Probes of ``tas``, ``alpha``, ``beta`` (0 means the variable is not monitored).
    """

    counts: tuple[int, int, int] = (3, 3, 3)

    def __post_init__(self) -> None:
        if len(self.counts) != 3 or any(c < 0 for c in self.counts):
            raise ValueError(f"probe counts must be 3 non-negative integers, got {self.counts!r}")

    @property
    def n_probes(self) -> int:
        """Total number of probe columns."""
        return int(sum(self.counts))

    @cached_property
    def variable_index(self) -> np.ndarray:
        """Variable (0 tas, 1 alpha, 2 beta) of each probe column, shape (n_probes,)."""
        return np.repeat(np.arange(3), self.counts).astype(np.int64)

    @cached_property
    def probe_number(self) -> np.ndarray:
        """Probe number within its variable, from 1, shape (n_probes,)."""
        return np.concatenate([np.arange(1, c + 1) for c in self.counts]).astype(np.int64)

    def column(self, variable: str, probe: int) -> int:
        """Column of probe ``probe`` (from 1) of ``variable``."""
        v = MONITORED.index(variable)
        if not 1 <= probe <= self.counts[v]:
            raise KeyError(f"{variable} has no probe {probe}")
        return int(sum(self.counts[:v]) + probe - 1)

    def label(self, column: int) -> tuple[str, int]:
        """``(variable, probe number)`` of a column."""
        return MONITORED[int(self.variable_index[column])], int(self.probe_number[column])

    @property
    def monitored(self) -> tuple[str, ...]:
        """Names of the variables that have at least one probe."""
        return tuple(name for name, c in zip(MONITORED, self.counts) if c > 0)


@dataclass
class StepBatch:
    """A run of consecutive IMU steps.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Source clock, s; increasing (a jump back or a gap becomes a ``data_gap`` event).
    imu : ndarray, shape (n, 6)
        ``[Ax, Ay, Az, p, q, r]``: specific force (m/s^2, FRD) and body rates (rad/s).
    attitude : ndarray, shape (n, 2)
        ``[phi, theta]``, rad; read only where ``attitude_fresh``.
    attitude_fresh : ndarray of bool, shape (n,)
    probes : ndarray, shape (n, n_probes)
        Probe readings in SI (m/s, rad), columns as :class:`ProbeLayout`; read only where fresh.
    probes_fresh : ndarray of bool, shape (n, n_probes)
    gravity : ndarray, shape (n,)
        Local gravity, m/s^2 (see :func:`adsmon.core.gravity.normal_gravity`).
    velocity : ndarray, shape (n, 3), optional
        GPS ground velocity NED (m/s), the latest sample held at each step (NaN where none is
        recent enough); None when the source has none. The pitot-only model needs it.
    landed : ndarray of bool, shape (n,), optional
        True where the source's own landed state (EXTENDED_SYS_STATE, ULog vehicle_land_detected,
        dataflash) says the vehicle is on the ground, held at each step; None when the source
        carries no landed state.
    heading : ndarray, shape (n,), optional
        The attitude's heading (yaw, rad from true north), read only where ``attitude_fresh``; NaN
        where the source gave none. None when the batch was built without one (the pitot-only
        model then starts its wind along the track).
    """

    t: np.ndarray
    imu: np.ndarray
    attitude: np.ndarray
    attitude_fresh: np.ndarray
    probes: np.ndarray
    probes_fresh: np.ndarray
    gravity: np.ndarray
    velocity: np.ndarray | None = None
    landed: np.ndarray | None = None
    heading: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.t)
        self.t = np.ascontiguousarray(self.t, dtype=np.float64)
        self.imu = np.ascontiguousarray(self.imu, dtype=np.float64).reshape(n, 6)
        self.attitude = np.ascontiguousarray(self.attitude, dtype=np.float64).reshape(n, 2)
        self.attitude_fresh = np.ascontiguousarray(self.attitude_fresh, dtype=np.bool_).reshape(n)
        self.probes = np.ascontiguousarray(self.probes, dtype=np.float64).reshape(n, -1)
        self.probes_fresh = np.ascontiguousarray(self.probes_fresh, dtype=np.bool_).reshape(self.probes.shape)
        self.gravity = np.ascontiguousarray(np.broadcast_to(self.gravity, (n,)), dtype=np.float64)
        if self.velocity is not None:
            self.velocity = np.ascontiguousarray(self.velocity, dtype=np.float64).reshape(n, 3)
        if self.landed is not None:
            self.landed = np.ascontiguousarray(self.landed, dtype=np.bool_).reshape(n)
        if self.heading is not None:
            self.heading = np.ascontiguousarray(self.heading, dtype=np.float64).reshape(n)

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, start: int, stop: int) -> StepBatch:
        """Steps ``start:stop`` as a new batch (views)."""
        s = np.s_[start:stop]
        return StepBatch(
            self.t[s],
            self.imu[s],
            self.attitude[s],
            self.attitude_fresh[s],
            self.probes[s],
            self.probes_fresh[s],
            self.gravity[s],
            None if self.velocity is None else self.velocity[s],
            None if self.landed is None else self.landed[s],
            None if self.heading is None else self.heading[s],
        )


@dataclass(frozen=True)
class Event:
    """Something the monitor decided or noticed (see DESIGN.md for the kinds).

    ``probe`` is the probe number from 1 (0 where the event is about a variable or the filter);
    ``variable`` is empty for filter-wide events. ``mse`` and ``threshold`` are SI squared;
    ``detail`` a short explanation where there is one (a link gone quiet).
    """

    t: float
    kind: str
    variable: str = ""
    probe: int = 0
    mse: float = float("nan")
    threshold: float = float("nan")
    detail: str = ""

    def as_dict(self) -> dict:
        """JSON-ready dict; NaN fields are left out."""
        out: dict = {"t": round(self.t, 6), "kind": self.kind}
        if self.variable:
            out["variable"] = self.variable
        if self.probe:
            out["probe"] = self.probe
        for key in ("mse", "threshold"):
            value = getattr(self, key)
            if np.isfinite(value):
                out[key] = float(f"{value:.6g}")
        if self.detail:
            out["detail"] = self.detail
        return out


@dataclass
class StepOutputs:
    """What the engine produced for a batch (NaN before the filter is initialised).

    Attributes
    ----------
    t : ndarray, shape (n,)
    state : ndarray, shape (n, 5)
        Posterior estimate ``[V_TAS, alpha, beta, phi, theta]``; on the five-state model its first
        three moved, through the prediction's gain, from eq. 30's consolidated measurement to
        ``fused`` (the value given); the cross-check's airspeed is ``fused``.
    fused : ndarray, shape (n, 3)
        Consolidated measurement of tas/alpha/beta where one was formed this step, else NaN: the
        healthy probes with eq. 30's MSE-reciprocal weights, or in moving air each weighed by its
        own noise (:data:`adsmon.core.monitor.OUTPUT_NOISE_FLOOR_RATIO`).
    innovation : ndarray, shape (n, n_probes)
        Probe minus predicted output where the probe was fresh, else NaN.
    mse : ndarray, shape (n, n_probes)
        Windowed innovation mean square (eq. 29).
    threshold : ndarray, shape (n, n_probes)
        Isolation threshold T.
    weight : ndarray, shape (n, n_probes)
        Eq. 30's fusion weight, the model's (0 for isolated or absent probes; the weights of a
        variable add to 1).
    isolated : ndarray of bool, shape (n, n_probes)
    events : list of Event
    noise : ndarray, shape (n, n_probes)
        Each probe's noise standard deviation as estimated from the data (SI; NaN while unknown).
    median : ndarray of bool, shape (n, 3)
        True where no probe of the variable was healthy and ``fused`` is the median of its readings.
    bias : ndarray, shape (n, 6)
        Estimated IMU biases ``[b_Ax, b_Ay, b_Az (m/s^2), b_p, b_q, b_r (rad/s)]`` (NaN for models
        without them).
    q_gain : ndarray, shape (n, 3)
        Gain of the adaptive process noise of tas, alpha, beta (1: as configured).
    """

    t: np.ndarray
    state: np.ndarray
    fused: np.ndarray
    innovation: np.ndarray
    mse: np.ndarray
    threshold: np.ndarray
    weight: np.ndarray
    isolated: np.ndarray
    events: list[Event]
    noise: np.ndarray
    median: np.ndarray
    bias: np.ndarray
    q_gain: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, start: int, stop: int) -> StepOutputs:
        """Steps ``start:stop`` as new outputs (views), with the events within those steps' times."""
        s = np.s_[start:stop]
        t = self.t[s]
        events = []
        if len(t) and np.isfinite(t).any():
            first, last = np.nanmin(t), np.nanmax(t)
            events = [e for e in self.events if first <= e.t <= last]
        values = {f.name: getattr(self, f.name)[s] for f in fields(self) if f.name not in ("t", "events")}
        return StepOutputs(t=t, events=events, **values)


Chunk = TypeVar("Chunk", StepBatch, StepOutputs)


def joined(parts: Sequence[Chunk]) -> Chunk:
    """Consecutive chunks (:class:`StepBatch` or :class:`StepOutputs`, at least one) as one: every
    array concatenated along the steps, the events chained (the one part itself if alone).

    Raises
    ------
    ValueError
        An optional array (a batch's ``velocity`` or ``landed``) present in some parts only.
    """
    if len(parts) == 1:
        return parts[0]
    values = {}
    for field in fields(parts[0]):
        each = [getattr(part, field.name) for part in parts]
        absent = [value is None for value in each]
        if any(absent) and not all(absent):
            raise ValueError(f"cannot join chunks of which only some have {field.name}")
        if absent[0]:
            values[field.name] = None
        elif isinstance(each[0], list):
            values[field.name] = [item for part in each for item in part]
        else:
            values[field.name] = np.concatenate(each)
    return type(parts[0])(**values)


def empty_outputs(t: np.ndarray, n_probes: int) -> StepOutputs:
    """NaN-filled outputs for ``len(t)`` steps."""
    n = len(t)

    def nan(*shape: int) -> np.ndarray:
        return np.full(shape, np.nan)

    return StepOutputs(
        t=np.asarray(t, dtype=float).copy(),
        state=nan(n, 5),
        fused=nan(n, 3),
        innovation=nan(n, n_probes),
        mse=nan(n, n_probes),
        threshold=nan(n, n_probes),
        weight=np.zeros((n, n_probes)),
        isolated=np.zeros((n, n_probes), dtype=np.bool_),
        events=[],
        noise=nan(n, n_probes),
        median=np.zeros((n, 3), dtype=np.bool_),
        bias=nan(n, 6),
        q_gain=nan(n, 3),
    )
