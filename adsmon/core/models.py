"""Which kinematic model monitors a source (DESIGN.md: chosen from what the source carries).

- The paper's five-state model (:class:`~adsmon.core.engine.FdiEngine`) when the source has
  angle-of-attack or sideslip probes, or no ground velocity.
- The pitot-only wind model (:class:`~adsmon.core.wind.WindEkf`) when it has airspeed probes only
  and a GPS ground velocity: there the five-state model could not observe alpha and beta.
- The cross-check (:class:`~adsmon.core.crosscheck.CrossCheck`) for airspeed probes only without a
  ground velocity: no model can predict them, so they are compared with each other only.
"""

from __future__ import annotations

from .config import EngineConfig
from .crosscheck import CrossCheck, PlainCrossCheck
from .engine import FdiEngine, Method, PlainEkf
from .types import ProbeLayout
from .wind import PlainWindEkf, WindEkf

FIVE_STATE = "five-state (V_TAS, alpha, beta, phi, theta)"


def uses_wind_model(layout: ProbeLayout, has_ground_velocity: bool) -> bool:
    """True for airspeed probes only, with a ground velocity to compare them with."""
    return has_ground_velocity and airspeed_only(layout)


def airspeed_only(layout: ProbeLayout) -> bool:
    """Airspeed probes and no vanes."""
    return layout.counts[0] > 0 and not layout.counts[1] and not layout.counts[2]


def model_name(layout: ProbeLayout, has_ground_velocity: bool) -> str:
    """The name the report gives the model."""
    if uses_wind_model(layout, has_ground_velocity):
        return WindEkf.model
    return CrossCheck.model if airspeed_only(layout) else FIVE_STATE


def engine_for(
    layout: ProbeLayout, has_ground_velocity: bool, config: EngineConfig | None = None, plain: bool = False
) -> Method:
    """The adaptive engine (or, with ``plain``, its plain baseline) on the source's model."""
    if uses_wind_model(layout, has_ground_velocity):
        return (PlainWindEkf if plain else WindEkf)(layout, config)
    if airspeed_only(layout):
        return (PlainCrossCheck if plain else CrossCheck)(layout, config)
    return (PlainEkf if plain else FdiEngine)(layout, config)
