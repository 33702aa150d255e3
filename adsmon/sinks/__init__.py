"""Sinks: where engine results go (JSON/CSV reports, the Rerun viewer, MAVLink alerts).

Every sink offers ``start(info)``, ``write(batch, outputs)`` once per chunk of steps,
``event(event)`` for events that do not come from the engine (a link going quiet) and
``close(counts)``. Sinks know nothing of the filter beyond its outputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from ..core.config import EngineConfig
from ..core.types import Event, ProbeLayout, StepBatch, StepOutputs


@dataclass
class RunInfo:
    """What a run is about, for the sinks' headers."""

    source: str
    layout: ProbeLayout
    probe_labels: dict[str, list[str]]
    config: EngineConfig
    imu: str = ""
    attitude: str = ""
    airspeed_conversion: str = ""
    notes: list[str] = field(default_factory=list)
    injected: dict | None = None
    model: str = "five-state (V_TAS, alpha, beta, phi, theta)"
    live: bool = False


class Sink(Protocol):
    def start(self, info: RunInfo) -> None: ...

    def write(self, batch: StepBatch, out: StepOutputs) -> None: ...

    def event(self, event: Event) -> None: ...

    def close(self, counts: dict[str, int]) -> None: ...
