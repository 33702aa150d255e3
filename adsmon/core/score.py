"""Scoring a run against its truth manifest (DESIGN.md, "Scoring"): detections, misses, false
alarms, wrong isolations. Pure: a report's events and a manifest in, plain dicts out.

- A fault is *detected* when its probe gets ``isolated`` at or after ``t_start`` (and before
  ``t_end``, or the end of the log); the delay is the detection time.
- A *false alarm* is an ``isolated`` event on a probe with no active fault.
- A *missed detection* is a fault with no such event in its window.
- A *wrong isolation* is a false alarm while another probe of the same variable is faulty.
- *Correct isolation* for a variable: the probes isolated during its faults are exactly the faulty ones.

A common-mode fault (``probe: "all"``) is a fault on every probe of its variable. An ``isolated``
event with no probe (absent, 0, None or ``"all"``; DESIGN.md's ``"detail": "common_mode"``) isolates
every probe of its variable: it detects a common-mode fault, and is a false alarm on each probe
where there is none.

Not alarms (DESIGN.md, "The report"): ``model_mismatch``/``model_restored`` (every probe disagrees
with the model, none is blamed; their share of the flight time is reported as ``model_mismatch_s``)
and ``monitoring_started``/``monitoring_stopped`` (outside the monitored phase).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping


def expand_faults(manifest: Mapping, probes_per_variable: Mapping[str, int]) -> list[dict]:
    """One entry per (fault, probe): common-mode faults become one per probe."""
    out = []
    for fault in manifest.get("faults", []):
        probes = (
            range(1, probes_per_variable.get(fault["variable"], 3) + 1)
            if fault["probe"] == "all"
            else [int(fault["probe"])]
        )
        for p in probes:
            t_end = fault.get("t_end")
            out.append({**fault, "probe": p, "t_end": math.inf if t_end is None else float(t_end)})
    return out


def expand_isolations(events: Iterable[Mapping], probes_per_variable: Mapping[str, int]) -> list[dict]:
    """The ``isolated`` events, one per probe: a variable-wide one (common mode) becomes one per probe."""
    out = []
    for e in events:
        if e.get("kind") != "isolated":
            continue
        probe = e.get("probe")
        if probe in (None, 0, "all"):
            n = probes_per_variable.get(e.get("variable"), 3)
            out += [{**e, "probe": p} for p in range(1, n + 1)]
        else:
            out.append(dict(e))
    return out


def model_mismatch_seconds(events: Iterable[Mapping], t_last: float) -> float:
    """Flight time (s) with at least one variable in ``model_mismatch``: from each such event to its
    variable's ``model_restored`` (or ``t_last``), the union over variables."""
    spans, open_at = [], {}
    for e in sorted(events, key=lambda e: e["t"]):
        kind, variable = e.get("kind"), e.get("variable", "")
        if kind == "model_mismatch" and variable not in open_at:
            open_at[variable] = float(e["t"])
        elif kind == "model_restored" and variable in open_at:
            spans.append((open_at.pop(variable), float(e["t"])))
    spans += [(t0, max(t0, t_last)) for t0 in open_at.values()]
    total, reach = 0.0, -math.inf
    for t0, t1 in sorted(spans):
        if t1 > reach:
            total += t1 - max(t0, reach)
            reach = t1
    return total


def score(
    manifest: Mapping,
    events: Iterable[Mapping],
    t_last: float,
    probes_per_variable: Mapping[str, int] | None = None,
) -> dict:
    """Score one run.

    Parameters
    ----------
    manifest : mapping
        The truth manifest (``faults`` with variable, probe, type, t_start, t_end).
    events : iterable of mappings
        The report's events (``t``, ``kind``, ``variable``, ``probe``).
    t_last : float
        End of the log, s (faults with no ``t_end`` last until then).
    probes_per_variable : mapping, optional
        Probe counts (for common-mode faults); 3 by default.

    Returns
    -------
    dict
        ``faults`` (each with ``detected`` and ``delay_s``), ``false_alarms``, ``wrong_isolations``,
        ``missed``, ``correct_isolation`` (per faulty variable), ``model_mismatch_s``.
    """
    events = list(events)
    faults = expand_faults(manifest, probes_per_variable or {})
    isolations = expand_isolations(events, probes_per_variable or {})

    def active(f: dict, t: float) -> bool:
        return f["t_start"] <= t < min(f["t_end"], t_last + 1e-9)

    scored = []
    for f in faults:
        hits = [
            e["t"]
            for e in isolations
            if (e.get("variable"), e.get("probe")) == (f["variable"], f["probe"]) and active(f, e["t"])
        ]
        first = min(hits) if hits else None
        scored.append(
            {
                "variable": f["variable"],
                "probe": f["probe"],
                "type": f["type"],
                "t_start": f["t_start"],
                "detected": first is not None,
                "delay_s": None if first is None else first - f["t_start"],
            }
        )
    false_alarms, wrong = [], []
    for e in isolations:
        key = (e.get("variable"), e.get("probe"))
        if any((f["variable"], f["probe"]) == key and active(f, e["t"]) for f in faults):
            continue
        alarm = {"t": e["t"], "variable": key[0], "probe": key[1]}
        false_alarms.append(alarm)
        if any(f["variable"] == key[0] and active(f, e["t"]) for f in faults):
            wrong.append(alarm)
    correct = {}
    for variable in sorted({f["variable"] for f in faults}):
        faulty = {f["probe"] for f in faults if f["variable"] == variable}
        windows = [f for f in faults if f["variable"] == variable]
        isolated = {
            e.get("probe")
            for e in isolations
            if e.get("variable") == variable and any(active(f, e["t"]) for f in windows)
        }
        correct[variable] = isolated == faulty
    return {
        "faults": scored,
        "missed": sum(not s["detected"] for s in scored),
        "false_alarms": false_alarms,
        "wrong_isolations": wrong,
        "correct_isolation": correct,
        "model_mismatch_s": model_mismatch_seconds(events, t_last),
    }
