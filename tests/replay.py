"""A real MAVLink sender for live tests and benches: replays a .tlog over UDP on 127.0.0.1."""

from __future__ import annotations

import functools
import os
import socket
import time

from pymavlink import mavutil


def tlog_packets(path) -> list[tuple[float, bytes]]:
    """(receive stamp s, raw packet bytes) of every valid message of a .tlog (a new list each call;
    the file is parsed once per process and content)."""
    st = os.stat(path)
    return list(_tlog_packets(os.fspath(path), st.st_size, st.st_mtime_ns))


@functools.cache
def _tlog_packets(path: str, size: int, mtime_ns: int) -> tuple[tuple[float, bytes], ...]:
    log = mavutil.mavlink_connection(path)
    out = []
    while (m := log.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            out.append((m._timestamp, bytes(m.get_msgbuf())))
    log.close()
    return tuple(out)


def send_udp(packets, port: int, speed: float = 10.0, start: int = 0, stop: int | None = None) -> int:
    """Send packets[start:stop] to 127.0.0.1:port, paced at ``speed`` times their recorded rate."""
    chosen = packets[start:stop]
    if not chosen:
        return 0
    t0_log = chosen[0][0]
    t0 = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for stamp, data in chosen:
            due = t0 + (stamp - t0_log) / speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            s.sendto(data, ("127.0.0.1", port))
    return len(chosen)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def simulated_tlog(
    path, seconds: float, imu_rate_hz: float, air_rate_hz: float, scenario: str = "none"
) -> None:
    """A B747 flight written by ``fault-injector simulate`` (in a subprocess, as a user runs it)."""
    import subprocess
    import sys

    subprocess.run(
        [
            sys.executable,
            "-m",
            "fault_injector",
            "simulate",
            "--aircraft",
            "B747",
            "--scenario",
            scenario,
            "--seconds",
            str(seconds),
            "--imu-rate",
            str(imu_rate_hz),
            "--air-rate",
            str(air_rate_hz),
            "--out",
            str(path),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
