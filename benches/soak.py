"""Soak: an hour of simulated telemetry over UDP on 127.0.0.1 into ``adsmon run --save --report``,
as fast as adsmon keeps up; prints the resident memory growth between the first and the last ten
minutes of the flight (``rss_growth_mb``) and checks that nothing was lost.

The flight is a synthetic pitch manoeuvre (exact kinematics) with three probes per variable,
encoded by the project's triplex log writer one minute at a time. Usage:
``python benches/soak.py [--minutes 60] [--speed 20]`` (``--speed``: times real time).
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from adsmon.synthetic import pitch_manoeuvre, truth  # noqa: E402
from fault_injector.faults import Corruptor  # noqa: E402
from fault_injector.flightlog import TriplexFlight, write_triplex_tlog  # noqa: E402
from fault_injector.triplex import TriplexConfig, TriplexEmulator  # noqa: E402
from tests.replay import free_udp_port, tlog_packets  # noqa: E402

IMU_HZ, AIR_HZ = 100, 25


def minute_of_packets(minute: int, emulator: TriplexEmulator, tmp: Path) -> list[tuple[float, bytes]]:
    t = 100.0 + minute * 60 + np.arange(60 * IMU_HZ) / IMU_HZ
    x, u = truth(pitch_manoeuvre(), t)
    rng = np.random.default_rng(minute)
    imu = u + rng.normal(0, [0.01] * 3 + [np.radians(0.01)] * 3, u.shape)
    air = slice(None, None, IMU_HZ // AIR_HZ)
    probes = {}
    for v, name in enumerate(("tas", "alpha", "beta")):
        values, present = emulator.probes(name, t[air], x[air, v])
        probes[name] = (t[air], values, present)
    n_slow = len(t[:: IMU_HZ // 10])
    flight = TriplexFlight(
        t_imu=t,
        imu=imu,
        t_attitude=t,
        attitude=np.column_stack([x[:, 3], x[:, 4], np.zeros(len(t))]),
        probes=probes,
        t_slow=t[:: IMU_HZ // 10],
        position=np.tile([np.radians(52.0), np.radians(4.4), 9000.0], (n_slow, 1)),
        ground_velocity=np.zeros((n_slow, 3)),
        pressure=np.tile([30800.0, 229.7], (n_slow, 1)),
        eas2tas=np.full(len(t[air]), 1.6),
    )
    path = tmp / f"m{minute}.tlog"
    write_triplex_tlog(path, flight)
    packets = tlog_packets(path)
    path.unlink()
    return packets


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=int, default=60)
    parser.add_argument("--speed", type=float, default=20.0)
    parser.add_argument("--no-save", action="store_true", help="Without the .rrd (to tell what grows).")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        port = free_udp_port()
        report = tmp / "soak.json"
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "adsmon",
                "run",
                f"udpin:127.0.0.1:{port}",
                "--report",
                str(report),
                "--quiet-after",
                "5",
                *([] if args.no_save else ["--save", str(tmp / "soak.rrd")]),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(4.0)
        emulator = TriplexEmulator(TriplexConfig(), Corruptor([]), seed=1)
        samples: dict[int, list[float]] = {}
        sent_imu = 0
        start = time.monotonic()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for minute in range(args.minutes):
                packets = minute_of_packets(minute, emulator, tmp)
                t0_log, t0 = packets[0][0], time.monotonic()
                for i, (stamp, data) in enumerate(packets):
                    if i % 50 == 0:
                        delay = t0 + (stamp - t0_log) / args.speed - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                    s.sendto(data, ("127.0.0.1", port))
                sent_imu += 60 * IMU_HZ
                samples.setdefault(minute, []).append(rss_mb(proc.pid))
        time.sleep(2.0)
        proc.terminate()
        proc.wait(timeout=60)
        counts = json.loads(report.read_text())["counts"]
    wall = time.monotonic() - start
    first = np.mean([v for m in range(min(10, args.minutes)) for v in samples[m]])
    last = np.mean([v for m in range(max(0, args.minutes - 10), args.minutes) for v in samples[m]])
    print(
        f"flight: {args.minutes} min streamed in {wall:.0f} s; imu sent {sent_imu}, received {counts['imu']}"
    )
    print(f"rss_first_10_min_mb: {first:.1f}; rss_last_10_min_mb: {last:.1f}")
    print("rss_by_minute_mb: " + " ".join(f"{samples[m][0]:.0f}" for m in range(0, args.minutes, 5)))
    print(f"rss_growth_mb: {last - first:.1f}")


if __name__ == "__main__":
    main()
