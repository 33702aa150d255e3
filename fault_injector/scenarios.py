"""Named fault scenarios (the paper's Table 1 and more) and user scenarios from TOML.

Built in (onset at ``t_fault``, one third into the flight unless given):

=============== ============================================================================
table1-1        alpha: oscillation on probes 1 & 2, 3 % of range
table1-2        beta: fast runaway on probes 1 & 2, 33 % of range
table1-3        tas: extra noise on probes 1 & 2, 3 % of range
table1-4        alpha and tas: oscillation of probes 1 & 2 of each, 4 % of range
perpignan       alpha: probes 1 & 2 stuck at the value they had (Perpignan, 2008)
triple-pitot    tas: common-mode slow runaway of every pitot, -10 % of range (iced pitots)
none            no fault
=============== ============================================================================

A TOML scenario file lists faults::

    [[fault]]
    variable = "alpha"     # tas, alpha or beta
    probe = 1              # a probe number, or "all" (common mode)
    type = "stuck"         # oscillation, runaway, noise, bias, drift, scale, spikes, stuck, dropout
    t_start = 30.0         # s, on the log's own clock
    t_end = 50.0           # optional
    amplitude = 0.05       # fraction of the operational range
    [fault.params]         # optional, per type: frequency_hz, ramp_s, over_s, factor, rate_hz
    ramp_s = 1.0
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

from .faults import FAULT_TYPES, RANGE, Fault, Oscillation, Runaway, Stuck
from .faults import ExtraNoise as Noise

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ScenarioError(ValueError):
    """An unknown scenario or an invalid scenario file (one line, naming the file and the key)."""


def builtin(name: str, t_fault: float) -> list[Fault]:
    """The faults of a built-in scenario with onset ``t_fault`` (s)."""
    pair = (1, 2)
    table = {
        "table1-1": [Oscillation("alpha", p, t_fault, amplitude=0.03, frequency_hz=0.5) for p in pair],
        "table1-2": [Runaway("beta", p, t_fault, amplitude=0.33, ramp_s=1.0) for p in pair],
        "table1-3": [Noise("tas", p, t_fault, amplitude=0.03) for p in pair],
        "table1-4": [
            Oscillation(v, p, t_fault, amplitude=0.04, frequency_hz=0.5)
            for v in ("alpha", "tas")
            for p in pair
        ],
        "perpignan": [Stuck("alpha", p, t_fault) for p in pair],
        "triple-pitot": [Runaway("tas", None, t_fault, amplitude=-0.10, ramp_s=30.0)],
        "none": [],
    }
    if name not in table:
        raise ScenarioError(f"unknown scenario '{name}' (built in: {', '.join(BUILTIN)}; or a .toml file)")
    return table[name]


BUILTIN = ("table1-1", "table1-2", "table1-3", "table1-4", "perpignan", "triple-pitot", "none")


def faults_from_mapping(table: dict, where: str) -> list[Fault]:
    """Faults from a parsed TOML table ``{"fault": [...]}``; errors name ``where`` and the key."""
    unknown = set(table) - {"fault"}
    if unknown:
        raise ScenarioError(f"{where}: unknown key '{sorted(unknown)[0]}' (expected [[fault]] tables)")
    faults = []
    for i, entry in enumerate(table.get("fault", [])):
        at = f"{where}: fault {i + 1}"
        if not isinstance(entry, dict):
            raise ScenarioError(f"{at}: expected a table")
        allowed = {"variable", "probe", "type", "t_start", "t_end", "amplitude", "params"}
        extra = set(entry) - allowed
        if extra:
            raise ScenarioError(f"{at}: unknown key '{sorted(extra)[0]}'")
        for key in ("variable", "type", "t_start"):
            if key not in entry:
                raise ScenarioError(f"{at}: missing '{key}'")
        if entry["variable"] not in RANGE:
            raise ScenarioError(f"{at}: invalid variable '{entry['variable']}' (tas, alpha or beta)")
        cls = FAULT_TYPES.get(entry["type"])
        if cls is None:
            raise ScenarioError(f"{at}: invalid type '{entry['type']}' ({', '.join(FAULT_TYPES)})")
        probe = entry.get("probe", "all")
        if probe == "all":
            probe = None
        elif not isinstance(probe, int) or probe < 1:
            raise ScenarioError(f'{at}: invalid probe {probe!r} (a number from 1, or "all")')
        params = entry.get("params", {})
        names = {f.name for f in dataclasses.fields(cls)} - {f.name for f in dataclasses.fields(Fault)}
        bad = set(params) - names
        if bad:
            raise ScenarioError(f"{at}: '{entry['type']}' has no parameter '{sorted(bad)[0]}'")
        t_start = _number(entry["t_start"], at, "t_start")
        t_end = None if entry.get("t_end") is None else _number(entry["t_end"], at, "t_end")
        amplitude = _number(entry.get("amplitude", 0.0), at, "amplitude")
        if t_end is not None and t_end <= t_start:
            raise ScenarioError(f"{at}: t_end must be after t_start")
        if amplitude < 0 and entry["type"] in UNSIGNED_AMPLITUDE:
            raise ScenarioError(
                f"{at}: amplitude {amplitude:g} is negative; a {entry['type']}'s size has no sign"
            )
        for key, value in params.items():
            if _number(value, at, f"params.{key}") <= 0 and key in POSITIVE_PARAMS:
                raise ScenarioError(f"{at}: params.{key} must be > 0, not {value!r}")
        faults.append(cls(entry["variable"], probe, t_start, t_end, amplitude, **params))
    return faults


#: Fault types whose amplitude is a size (a sign would mean nothing); others' sign is a direction.
UNSIGNED_AMPLITUDE = ("oscillation", "noise", "spikes")
POSITIVE_PARAMS = ("frequency_hz", "ramp_s", "over_s", "rate_hz")


def _number(value, at: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"{at}: {key} must be a finite number, not {value!r}")
    return float(value)


def check_fits(
    faults: list[Fault], probes: dict[str, int], t_first: float, t_last: float, scenario: str
) -> None:
    """Refuse faults the flight cannot carry, so that no manifest lists a fault never applied.

    Parameters
    ----------
    faults : list of Fault
    probes : dict
        Probes per variable after emulation (0 or absent: the log has none of that variable).
    t_first, t_last : float
        The log's first and last IMU times, s, on its own clock.
    scenario : str
        Its name or file, for the message.

    Raises
    ------
    ScenarioError
        One line naming the scenario, the fault and what does not fit.
    """
    for i, f in enumerate(faults):
        at = f"scenario {scenario}: fault {i + 1} ({f.variable})"
        count = probes.get(f.variable, 0)
        if count == 0:
            raise ScenarioError(f"{at}: the log has no {f.variable} probe to corrupt")
        if f.probe is not None and f.probe > count:
            raise ScenarioError(f"{at}: probe {f.probe}, but there are {count} {f.variable} probes")
        if not t_first <= f.t_start < t_last:
            raise ScenarioError(
                f"{at}: starts at {f.t_start:.2f} s, outside the log ({t_first:.2f} to {t_last:.2f} s "
                "on its own clock)"
            )


def load_scenario(spec: str, t_fault: float) -> tuple[str, list[Fault]]:
    """A built-in name or a TOML file path -> (name, faults)."""
    path = Path(spec)
    if spec.endswith(".toml"):
        try:
            table = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ScenarioError(f"{path}: no such scenario file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
        return path.stem, faults_from_mapping(table, str(path))
    return spec, builtin(spec, t_fault)
