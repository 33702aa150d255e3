"""Any log adsmon reads in, a triplex .tlog out: the log's own air data copied into N probes and
corrupted. The log's IMU, attitude, position and pressure pass through unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adsmon.core.assemble import assemble, isa_eas_to_tas, isa_troposphere
from adsmon.core.config import MONITORED
from adsmon.core.recording import Recording

from .faults import Corruptor, Fault
from .flightlog import TriplexFlight, spec_dict, write_outputs
from .triplex import TriplexConfig, TriplexEmulator


def recording_streams(
    rec: Recording, faults: list[Fault], seed: int, triplex: TriplexConfig
) -> TriplexFlight:
    """Triplex streams from a real log: each monitored variable's first probe becomes N probes."""
    a = assemble(rec)
    b = a.batch
    probes = {}
    for v, name in enumerate(MONITORED):
        if not a.layout.counts[v]:
            continue
        col = a.layout.column(name, 1)
        fresh = b.probes_fresh[:, col]
        emulator = TriplexEmulator(triplex, Corruptor(faults, seed), seed)
        values, present = emulator.probes(name, b.t[fresh], b.probes[fresh, col])
        probes[name] = (b.t[fresh], values, present)
    t_air = probes["tas"][0]
    positions = rec.of_kind("position")
    if positions:
        pos = positions[0]
        t_slow = pos.t
        position = np.column_stack([pos.values[:, 0], np.zeros(len(pos)), pos.values[:, 1]])
        alt_air = np.interp(t_air, pos.t, pos.values[:, 1])
    else:
        t_slow, position, alt_air = np.array([]), np.zeros((0, 3)), np.zeros(len(t_air))
    velocities = rec.of_kind("velocity")
    ground_velocity = (
        np.column_stack([np.interp(t_slow, velocities[0].t, velocities[0].values[:, i]) for i in range(3)])
        if velocities and len(t_slow)
        else np.zeros((len(t_slow), 3))
    )
    pressures = rec.of_kind("pressure")
    if pressures and len(t_slow):
        pressure = np.column_stack(
            [np.interp(t_slow, pressures[0].t, pressures[0].values[:, i]) for i in range(2)]
        )
    else:  # the ISA at the logged altitude
        pressure = np.column_stack(isa_troposphere(position[:, 2]))
    att_fresh = b.attitude_fresh
    heading = b.heading[att_fresh] if b.heading is not None else np.full(int(att_fresh.sum()), np.nan)
    attitude = np.column_stack([b.attitude[att_fresh], heading])
    return TriplexFlight(
        t_imu=b.t,
        imu=b.imu,
        t_attitude=b.t[att_fresh],
        attitude=attitude,
        probes=probes,
        t_slow=t_slow,
        position=position,
        ground_velocity=ground_velocity,
        pressure=pressure,
        eas2tas=isa_eas_to_tas(alt_air),
        extra={
            "imu": a.imu_label,
            "probes_from": a.probe_labels,
            "airspeed_conversion": a.airspeed_conversion,
        },
    )


def corrupt_log(
    rec: Recording,
    out: str | Path,
    faults: list[Fault],
    seed: int,
    scenario: str,
    triplex: TriplexConfig | None = None,
    imu_message: str = "HIGHRES_IMU",
) -> dict:
    """Write the corrupted triplex log ``out`` of a log read into ``rec`` and its manifest; return
    the manifest."""
    triplex = triplex or TriplexConfig()
    streams = recording_streams(rec, faults, seed, triplex)
    return write_outputs(
        out,
        streams,
        faults,
        seed,
        imu_message,
        None,
        scenario=scenario,
        source=rec.source,
        triplex=spec_dict(triplex),
        **streams.extra,
    )
