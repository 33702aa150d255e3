"""MAVLink alerts: a STATUSTEXT (severity WARNING) back on the link when a probe is isolated or
re-admitted, so that a ground station shows it."""

from __future__ import annotations

from pymavlink import mavutil

from ..core.types import Event, StepBatch, StepOutputs
from . import RunInfo

ALERT_KINDS = ("isolated", "readmitted", "variable_lost", "variable_restored")


def alert_text(event: Event) -> str:
    """At most 50 characters, as STATUSTEXT allows."""
    who = f"{event.variable} probe {event.probe}" if event.probe else event.variable
    return f"adsmon: {who} {event.kind.replace('_', ' ')}"[:50]


class MavlinkAlertSink:
    """Sends alerts through a pymavlink connection (the live link itself)."""

    def __init__(self, connection_getter) -> None:
        self._connection = connection_getter
        self.sent: list[str] = []

    def start(self, info: RunInfo) -> None:
        pass

    def write(self, batch: StepBatch, out: StepOutputs) -> None:
        for e in out.events:
            self.event(e)

    def event(self, event: Event) -> None:
        if event.kind not in ALERT_KINDS:
            return
        conn = self._connection()
        if conn is None:
            return
        text = alert_text(event)
        try:
            conn.mav.statustext_send(mavutil.mavlink.MAV_SEVERITY_WARNING, text.encode())
            self.sent.append(text)
        except OSError:
            pass  # the link is down: the report still has the event

    def close(self, counts: dict[str, int]) -> None:
        pass
