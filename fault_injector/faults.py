"""Probe faults: one small frozen dataclass per type, seeded, composable, with t_start and t_end.

Amplitudes are fractions of the variable's operational range, as in the paper's Table 1
(:data:`RANGE`: tas 0-300 m/s, alpha and beta +-0.35 rad). A fault on ``probe=None`` is common
mode: it hits every probe of the variable at once (three iced pitots).

Each fault turns clean readings into corrupted ones, for whole arrays or consecutive chunks of a
live stream alike (:class:`Corruptor` keeps the state a fault needs between chunks, such as the
value a stuck vane froze at). The injector knows nothing of the filter.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass, field
from typing import ClassVar

import numpy as np

RANGE = {"tas": (0.0, 300.0), "alpha": (-0.35, 0.35), "beta": (-0.35, 0.35)}


def span(variable: str) -> float:
    """Width of the operational range of a variable (SI)."""
    lo, hi = RANGE[variable]
    return hi - lo


@dataclass(frozen=True)
class Fault:
    """Base of all faults.

    Attributes
    ----------
    variable : str
        ``tas``, ``alpha`` or ``beta``.
    probe : int or None
        Probe number from 1; None for a common-mode fault on every probe.
    t_start, t_end : float
        Active for ``t_start <= t < t_end`` (``t_end`` None: to the end), source clock, s.
    amplitude : float
        Fraction of the operational range.
    """

    type: ClassVar[str] = ""
    variable: str
    probe: int | None
    t_start: float
    t_end: float | None = None
    amplitude: float = 0.0

    def active(self, t: np.ndarray) -> np.ndarray:
        """Where the fault is on, shape (n,) bool."""
        on = t >= self.t_start
        return on if self.t_end is None else on & (t < self.t_end)

    def offset(self, t: np.ndarray, clean: np.ndarray, state: dict, rng: np.random.Generator) -> np.ndarray:
        """What to add to the clean readings where active (SI); subclasses override."""
        return np.zeros_like(clean)

    def params(self) -> dict:
        """Type-specific parameters (for the truth manifest)."""
        base = {"variable", "probe", "t_start", "t_end", "amplitude"}
        return {k: v for k, v in asdict(self).items() if k not in base}

    def manifest(self) -> dict:
        """The DESIGN.md manifest entry."""
        return {
            "variable": self.variable,
            "probe": self.probe if self.probe is not None else "all",
            "type": self.type,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "amplitude": self.amplitude,
            "params": self.params(),
        }


@dataclass(frozen=True)
class Oscillation(Fault):
    """A sinusoid of ``amplitude`` (fraction of range) at ``frequency_hz`` (Table 1, scenarios 1 and 4)."""

    type: ClassVar[str] = "oscillation"
    frequency_hz: float = 0.5

    def offset(self, t, clean, state, rng):
        return (
            self.amplitude * span(self.variable) * np.sin(2 * np.pi * self.frequency_hz * (t - self.t_start))
        )


@dataclass(frozen=True)
class Runaway(Fault):
    """A ramp to ``amplitude`` over ``ramp_s`` seconds, then a hold (fast: 1-2 s; slow: tens of s)."""

    type: ClassVar[str] = "runaway"
    ramp_s: float = 2.0

    def offset(self, t, clean, state, rng):
        frac = np.clip((t - self.t_start) / max(self.ramp_s, 1e-9), 0.0, 1.0)
        return self.amplitude * span(self.variable) * frac


@dataclass(frozen=True)
class ExtraNoise(Fault):
    """White noise of standard deviation ``amplitude`` (fraction of range) (Table 1, scenario 3)."""

    type: ClassVar[str] = "noise"

    def offset(self, t, clean, state, rng):
        return rng.normal(0.0, self.amplitude * span(self.variable), size=len(t))


@dataclass(frozen=True)
class Bias(Fault):
    """A constant offset of ``amplitude`` (fraction of range)."""

    type: ClassVar[str] = "bias"

    def offset(self, t, clean, state, rng):
        return np.full(len(t), self.amplitude * span(self.variable))


@dataclass(frozen=True)
class Drift(Fault):
    """A slow linear drift reaching ``amplitude`` after ``over_s`` seconds and going on (icing)."""

    type: ClassVar[str] = "drift"
    over_s: float = 60.0

    def offset(self, t, clean, state, rng):
        return self.amplitude * span(self.variable) * (t - self.t_start) / self.over_s


@dataclass(frozen=True)
class ScaleFactor(Fault):
    """The reading multiplied by ``factor`` (a miscalibrated probe)."""

    type: ClassVar[str] = "scale"
    factor: float = 1.1

    def offset(self, t, clean, state, rng):
        return (self.factor - 1.0) * clean


@dataclass(frozen=True)
class Spikes(Fault):
    """Outliers of +-``amplitude`` (fraction of range) at random, ``rate_hz`` per second on average."""

    type: ClassVar[str] = "spikes"
    rate_hz: float = 1.0

    def offset(self, t, clean, state, rng):
        # Per-sample probability rate * dt, dt from the previous sample (kept across chunks), and
        # one (hit, sign) draw per sample, so that chunked and whole runs give the same spikes.
        prev = state.get("t_prev", t[0] if len(t) else 0.0)
        dt = np.diff(np.concatenate([[prev], t]))
        if len(t):
            state["t_prev"] = t[-1]
        draws = rng.random((len(t), 2))
        hit = draws[:, 0] < self.rate_hz * dt
        sign = np.where(draws[:, 1] < 0.5, -1.0, 1.0)
        return np.where(hit, sign * self.amplitude * span(self.variable), 0.0)


@dataclass(frozen=True)
class Stuck(Fault):
    """The reading freezes at its value when the fault starts (two AoA vanes, Perpignan 2008)."""

    type: ClassVar[str] = "stuck"

    def offset(self, t, clean, state, rng):
        if "value" not in state:
            on = self.active(t)
            if not on.any():
                return np.zeros_like(clean)
            state["value"] = float(clean[np.argmax(on)])
        return state["value"] - clean


@dataclass(frozen=True)
class Dropout(Fault):
    """Samples missing while active (no reading at all)."""

    type: ClassVar[str] = "dropout"


FAULT_TYPES: dict[str, type[Fault]] = {
    cls.type: cls
    for cls in (Oscillation, Runaway, ExtraNoise, Bias, Drift, ScaleFactor, Spikes, Stuck, Dropout)
}


@dataclass
class Corruptor:
    """Applies a list of faults to the probes of one variable, chunk after chunk.

    Parameters
    ----------
    faults : list of Fault
    seed : int
        Random faults (noise, spikes) draw from a generator seeded by (seed, variable, probe, index).
    """

    faults: list[Fault]
    seed: int = 0
    _state: dict = field(default_factory=dict)
    _rngs: dict = field(default_factory=dict)

    def apply(
        self, variable: str, probe: int, t: np.ndarray, clean: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Corrupted readings and a presence mask for probe ``probe`` of ``variable``.

        Parameters
        ----------
        t : ndarray, shape (n,)
        clean : ndarray, shape (n,)

        Returns
        -------
        values : ndarray, shape (n,)
        present : ndarray of bool, shape (n,)
        """
        t = np.asarray(t, dtype=float)
        values = np.array(clean, dtype=float, copy=True)
        present = np.ones(len(t), dtype=bool)
        for index, fault in enumerate(self.faults):
            if fault.variable != variable or (fault.probe is not None and fault.probe != probe):
                continue
            on = fault.active(t)
            if not on.any():
                continue
            key = (variable, probe, index)
            rng = self._rngs.get(key)
            if rng is None:
                salt = zlib.crc32(f"{variable}/{probe}/{index}".encode())
                rng = self._rngs[key] = np.random.default_rng([self.seed, salt])
            if isinstance(fault, Dropout):
                present &= ~on
                continue
            state = self._state.setdefault(key, {})
            delta = fault.offset(t[on], clean[on], state, rng)
            values[on] += delta
        return values, present
