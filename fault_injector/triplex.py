"""Triplex emulation: one air-data channel becomes N probes, each with its own noise, bias and lag.

Works on a whole log and on a live stream alike: :class:`TriplexEmulator` keeps each probe's lag
state and random generator between chunks.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from .faults import Corruptor


@dataclass(frozen=True)
class TriplexConfig:
    """How the probes differ from the channel they copy.

    Attributes
    ----------
    n_probes : int
        Probes per variable (3 by default).
    sigma : dict
        Independent white noise per probe, SI (m/s for tas, rad for alpha/beta).
    bias : dict
        Per-variable tuple of constant offsets, one per probe (SI); missing: none.
    lag_s : dict
        Per-variable tuple of first-order lag time constants, one per probe (s); missing: none.
    probe_sigma : dict
        Per-variable tuple of white-noise levels, one per probe (SI); where given it replaces
        ``sigma`` (each probe its own noise, as real probes have).
    scale_error : dict
        Per-variable tuple of scale-factor errors, one per probe (0.01: reads 1 % high).
    """

    n_probes: int = 3
    sigma: dict = field(
        default_factory=lambda: {"tas": 0.1, "alpha": math.radians(0.1), "beta": math.radians(0.1)}
    )
    bias: dict = field(default_factory=dict)
    lag_s: dict = field(default_factory=dict)
    probe_sigma: dict = field(default_factory=dict)
    scale_error: dict = field(default_factory=dict)

    def noise(self, variable: str, probe: int) -> float:
        """White-noise level of probe ``probe`` (from 1) of ``variable``, SI."""
        own = self.probe_sigma.get(variable, ())
        return float(own[probe - 1]) if len(own) >= probe else float(self.sigma[variable])

    def __post_init__(self) -> None:
        if self.n_probes < 1:
            raise ValueError(f"n_probes must be >= 1, got {self.n_probes}")


class TriplexEmulator:
    """Duplicates channels into probes and corrupts them with a :class:`Corruptor`.

    Parameters
    ----------
    config : TriplexConfig
    corruptor : Corruptor
        The faults (may be empty).
    seed : int
    """

    def __init__(self, config: TriplexConfig, corruptor: Corruptor, seed: int = 0) -> None:
        self.config = config
        self.corruptor = corruptor
        self.seed = seed
        self._lag_state: dict[tuple[str, int], tuple[float, float]] = {}
        self._rngs: dict[tuple[str, int], np.random.Generator] = {}

    def _rng(self, variable: str, probe: int) -> np.random.Generator:
        key = (variable, probe)
        if key not in self._rngs:
            self._rngs[key] = np.random.default_rng(
                [self.seed, zlib.crc32(f"noise/{variable}/{probe}".encode())]
            )
        return self._rngs[key]

    def probes(self, variable: str, t: np.ndarray, source: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Probe readings of one variable.

        Parameters
        ----------
        variable : str
        t : ndarray, shape (n,)
            Sample times, s (consecutive chunks of one stream).
        source : ndarray, shape (n,)
            The channel copied (the truth in a simulation, the real probe in a log), SI.

        Returns
        -------
        values : ndarray, shape (n_probes, n)
        present : ndarray of bool, shape (n_probes, n)
        """
        cfg = self.config
        t = np.asarray(t, dtype=float)
        source = np.asarray(source, dtype=float)
        out = np.empty((cfg.n_probes, len(t)))
        present = np.empty((cfg.n_probes, len(t)), dtype=bool)
        for p in range(1, cfg.n_probes + 1):
            clean = self._lag(variable, p, t, source)
            scale = cfg.scale_error.get(variable, ())
            if len(scale) >= p:
                clean = clean * (1.0 + scale[p - 1])
            bias = cfg.bias.get(variable, ())
            if len(bias) >= p:
                clean = clean + bias[p - 1]
            clean = clean + self._rng(variable, p).normal(0.0, cfg.noise(variable, p), len(t))
            out[p - 1], present[p - 1] = self.corruptor.apply(variable, p, t, clean)
        return out, present

    def _lag(self, variable: str, probe: int, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        taus = self.config.lag_s.get(variable, ())
        tau = taus[probe - 1] if len(taus) >= probe else 0.0
        if tau <= 0 or not len(t):
            return x
        y = np.empty_like(x)
        t_prev, y_prev = self._lag_state.get((variable, probe), (t[0], x[0]))
        for i in range(len(t)):
            a = math.exp(-max(t[i] - t_prev, 0.0) / tau)
            y_prev = a * y_prev + (1 - a) * x[i]
            y[i] = y_prev
            t_prev = t[i]
        self._lag_state[(variable, probe)] = (t_prev, y_prev)
        return y
