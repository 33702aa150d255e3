"""The live counterpart of :func:`adsmon.core.assemble.assemble`: samples in, engine steps out.

A :class:`StreamingAssembler` follows an :class:`~adsmon.core.assemble.AssemblyPlan` (made from the
first seconds of a link) and accepts samples exactly as a
:class:`~adsmon.core.recording.ChannelCollector` does, so the same adapters feed either. Each
sample of the plan's IMU closes one step, carrying the air data and attitude that arrived since
the previous one (the last of each; earlier ones are counted as superseded). Rules and counts are
those of the offline assembly, applied in arrival order. A step stays open until a sample with a
later time arrives or :meth:`StreamingAssembler.flush` is called (the link is idle), so that air
data stamped with the same instant as the IMU sample joins its step even when it arrives after it.

The plan's landed-state channel is held into each step as offline (the newest state at or before
the step; False before the first). What is a probe is the plan's (``not_a_probe`` is accepted and
ignored). A vehicle reboot (``new_session``) restarts the clock: the steps after it start again
from the new boot time (the engine sees the jump back as a gap and re-initialises);
``sessions`` counts the boots seen.
"""

from __future__ import annotations

import math

import numpy as np

from .assemble import SAME_INSTANT_S, AssemblyPlan, eas_to_tas_factor
from .gravity import normal_gravity
from .types import StepBatch

#: No attitude sample waiting: its time, phi, theta and psi.
_NO_ATTITUDE = (math.nan, math.nan, math.nan, math.nan)


class StreamingAssembler:
    """Builds steps one IMU sample at a time.

    Parameters
    ----------
    plan : AssemblyPlan
    """

    def __init__(self, plan: AssemblyPlan) -> None:
        self.plan = plan
        self._column = {key: j for j, key in enumerate(plan.probes)}
        n = len(plan.probes)
        self._pending = np.full(n, np.nan)
        self._pending_t = np.full(n, np.nan)
        self._pending_att = _NO_ATTITUDE
        self._velocity = (math.nan, (math.nan, math.nan, math.nan))  # t, NED
        self._landed_t = -math.inf
        self._landed = False
        self.sessions = 1
        self._hold = dict(plan.start)
        self._gravity = self._gravity_now()
        self._last_imu_t = -math.inf
        self._open: tuple[float, tuple] | None = None
        self._rows: list[tuple] = []
        self.counts: dict[str, int] = {}

    def _count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def _gravity_now(self) -> float:
        pos = self._hold.get("position")
        return float(normal_gravity(pos[0], pos[1])) if pos is not None else self.plan.gravity_default

    def _eas2tas(self) -> float:
        method = self.plan.conversion
        source = {"e2t": "eas2tas", "pressure": "pressure", "isa": "position"}.get(method)
        if source not in self._hold:
            return 1.0
        return float(eas_to_tas_factor(method, np.array([self._hold[source]], dtype=float))[0])

    def add(
        self, kind: str, label: str, t: float, values, priority: int = 1, estimated: bool = False
    ) -> None:
        """Take one sample (the :meth:`ChannelCollector.add` signature)."""
        if t != t:  # NaN: no place on the clock yet
            self._count(f"dropped_{'air' if kind in ('tas', 'eas', 'alpha', 'beta') else kind}_no_time")
            return
        plan = self.plan
        if self._open is not None and t > self._open[0] + SAME_INSTANT_S:
            self.flush()
        if kind == "imu":
            if label != plan.imu:
                return
            self._open_step(t, values)
        elif kind == "attitude":
            if label != plan.attitude:
                return
            self._count("attitude")
            if self._pending_att[0] == self._pending_att[0]:
                self._count("dropped_attitude_superseded")
            self._pending_att = (t, values[0], values[1], values[2])
        elif kind in ("tas", "eas", "alpha", "beta"):
            j = self._column.get((kind, label))
            if j is None:
                return
            self._count("air")
            value = float(values)
            if kind == "eas":
                value *= self._eas2tas()
            if self._pending_t[j] == self._pending_t[j]:
                self._count("dropped_air_superseded")
            self._pending[j] = value
            self._pending_t[j] = t
        elif kind in ("eas2tas", "pressure") and label == plan.conversion_label:
            self._hold[kind] = tuple(np.atleast_1d(values))
        elif kind == "velocity" and label == plan.velocity_label:
            self._velocity = (t, tuple(values))
        elif kind == "landed" and label == plan.landed_label:
            if t >= self._landed_t:  # a state: the newest wins (offline sorts, keeps the last)
                self._landed_t = t
                self._landed = float(np.atleast_1d(values)[0]) > 0.5
        elif kind == "position" and label == plan.position_label:
            self._hold["position"] = tuple(values)
            self._gravity = self._gravity_now()

    def not_a_probe(self, kind: str, label: str, reason: str | None) -> None:
        """Accepted for the adapters' sake; the plan already decided what is a probe."""

    def new_session(self) -> None:
        """The vehicle rebooted: close the open step and start the clock again."""
        self.flush()
        self.sessions += 1
        self._count("reboots")
        self._last_imu_t = -math.inf
        self._pending_t[:] = np.nan
        self._pending_att = _NO_ATTITUDE
        self._velocity = (math.nan, (math.nan, math.nan, math.nan))
        self._landed_t = -math.inf
        self._landed = False

    def _open_step(self, t: float, imu) -> None:
        if t <= self._last_imu_t:
            self._count("dropped_imu_late" if t < self._last_imu_t else "dropped_imu_repeated_time")
            return
        self.flush()
        self._last_imu_t = t
        self._open = (t, tuple(imu))

    def flush(self) -> None:
        """Close the open step (the link is idle, or the stream ended)."""
        if self._open is None:
            return
        t, imu = self._open
        self._open = None
        max_age = self.plan.max_age_s
        held = self._pending_t == self._pending_t
        # A sample stamped after this step (its IMU message came late) waits for the next step.
        newer = held & (self._pending_t > t + SAME_INSTANT_S)
        fresh = held & ~newer & (t - self._pending_t <= max_age)
        stale = held & ~newer & ~fresh
        if stale.any():
            self._count("dropped_air_no_imu_step", int(stale.sum()))
        t_att, phi, theta, psi = self._pending_att
        att_held = t_att == t_att
        att_newer = att_held and t_att > t + SAME_INSTANT_S
        att_fresh = att_held and not att_newer and t - t_att <= max_age
        if att_held and not att_newer and not att_fresh:
            self._count("dropped_attitude_no_imu_step")
        t_vel, vel = self._velocity
        if not (t_vel <= t + SAME_INSTANT_S and t - t_vel <= self.plan.velocity_max_age_s):
            vel = (math.nan, math.nan, math.nan)
        landed = self._landed and self._landed_t <= t + SAME_INSTANT_S
        self._rows.append(
            (t, imu, phi, theta, psi, att_fresh, self._pending.copy(), fresh, self._gravity, vel, landed)
        )
        self._pending_t[~newer] = np.nan
        if not att_newer:
            self._pending_att = _NO_ATTITUDE
        self._count("imu")

    @property
    def has_steps(self) -> bool:
        """True when a step has been completed since the last :meth:`take`."""
        return bool(self._rows)

    def take(self) -> StepBatch | None:
        """The steps completed since the last call (None if there are none)."""
        rows = self._rows
        if not rows:
            return None
        self._rows = []
        t, imu, phi, theta, psi, att_fresh, probes, fresh, gravity, vel, landed = zip(*rows)
        return StepBatch(
            np.array(t),
            np.array(imu),
            np.column_stack([phi, theta]),
            np.array(att_fresh),
            np.array(probes),
            np.array(fresh),
            np.array(gravity),
            np.array(vel) if self.plan.velocity_label is not None else None,
            np.array(landed) if self.plan.landed_label is not None else None,
            np.array(psi),
        )
