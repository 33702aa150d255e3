"""A live link in, the same link out with emulated and corrupted probes added.

Every message is forwarded byte for byte. Each VFR_HUD and AOA_SSA also becomes N
NAMED_VALUE_FLOAT probes (TASn, AOAn, SSAn), sent as the same vehicle, stamped with its latest boot
time. VFR_HUD's airspeed is EAS: the TASn probes are true airspeed, converted as adsmon converts
(the latest AIRSPEED_AUTOCAL EAS2TAS, else SCALED_PRESSURE's static pressure and temperature,
else the ISA at GLOBAL_POSITION_INT's altitude); before any of these has arrived no TASn is sent
(counted as ``tas_unconverted``). Fault times count from the first message received.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from adsmon.core.assemble import eas_to_tas_factor  # noqa: E402

from .faults import Corruptor, Fault  # noqa: E402
from .triplex import TriplexConfig, TriplexEmulator  # noqa: E402


def run_proxy(
    in_link: str,
    out_link: str,
    faults: list[Fault],
    seed: int,
    triplex: TriplexConfig,
    seconds: float | None = None,
    should_stop=lambda: False,
) -> dict[str, int]:
    """Forward ``in_link`` to ``out_link`` until ``seconds`` pass or ``should_stop()``; return counts."""
    with contextlib.redirect_stdout(io.StringIO()):
        src = mavutil.mavlink_connection(in_link, robust_parsing=True)
        dst = mavutil.mavlink_connection(out_link, source_system=1)
    emulator = TriplexEmulator(triplex, Corruptor(faults, seed), seed)
    encoders: dict[int, mavlink.MAVLink] = {}
    stats = {"forwarded": 0, "added": 0, "tas_unconverted": 0}
    t0: float | None = None
    boot_ms = 0
    # The latest value of each source of the EAS-to-TAS factor, best first (as adsmon.core.assemble).
    conversion: dict[str, tuple[float, ...]] = {}
    end = None if seconds is None else time.monotonic() + seconds
    try:
        while not should_stop() and (end is None or time.monotonic() < end):
            msg = src.recv_match(blocking=True, timeout=0.05)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            now = time.monotonic()
            t0 = now if t0 is None else t0
            dst.write(msg.get_msgbuf())
            stats["forwarded"] += 1
            mtype = msg.get_type()
            boot_ms = getattr(msg, "time_boot_ms", boot_ms)
            if mtype == "AIRSPEED_AUTOCAL" and msg.EAS2TAS > 0:
                conversion["e2t"] = (msg.EAS2TAS,)
                continue
            if mtype == "SCALED_PRESSURE" and msg.press_abs > 0:
                conversion["pressure"] = (msg.press_abs * 100.0, msg.temperature / 100.0 + 273.15)
                continue
            if mtype == "GLOBAL_POSITION_INT":
                conversion["isa"] = (0.0, msg.alt * 1e-3)
                continue
            if mtype == "VFR_HUD":
                method = next((m for m in ("e2t", "pressure", "isa") if m in conversion), None)
                if method is None:
                    stats["tas_unconverted"] += 1
                    continue
                factor = float(eas_to_tas_factor(method, np.array([conversion[method]]))[0])
                readings = {"tas": msg.airspeed * factor}
            elif mtype == "AOA_SSA":
                readings = {"alpha": math.radians(msg.AOA), "beta": math.radians(msg.SSA)}
            else:
                continue
            sysid = msg.get_srcSystem()
            enc = encoders.setdefault(
                sysid, mavlink.MAVLink(None, srcSystem=sysid, srcComponent=msg.get_srcComponent())
            )
            for variable, value in readings.items():
                values, present = emulator.probes(variable, [now - t0], [value])
                prefix = {"tas": "TAS", "alpha": "AOA", "beta": "SSA"}[variable]
                for p in range(values.shape[0]):
                    if not present[p, 0]:
                        continue
                    out = values[p, 0] if variable == "tas" else math.degrees(values[p, 0])
                    packet = enc.named_value_float_encode(boot_ms, f"{prefix}{p + 1}".encode(), out).pack(enc)
                    enc.seq = (enc.seq + 1) % 256
                    dst.write(packet)
                    stats["added"] += 1
    finally:
        src.close()
        dst.close()
    return stats
