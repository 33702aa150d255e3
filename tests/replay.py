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


# Flow control: the receiver's socket is never let fill up, however busy the machine is (a
# datagram sent into a full buffer is lost). Linux shows each socket's queued bytes in
# /proc/net/udp; where it cannot be read, the pacing alone is all there is.
QUEUE_LIMIT_BYTES = 128 * 1024  # well under the smallest receive buffer (Linux's default 208 KiB)
CHECK_EVERY = 16  # datagrams between looks at the queue
DRAIN_WAIT_S = 120.0  # a receiver that reads nothing for this long has failed: send on, let it show


def rx_queue(port: int) -> int | None:
    """Bytes waiting in the IPv4 UDP socket bound to 127.0.0.1:port (or any address), if known."""
    try:
        with open("/proc/net/udp") as f:
            lines = f.read().splitlines()[1:]
    except OSError:
        return None
    wanted = f":{port:04X}"
    for line in lines:
        fields = line.split()
        if len(fields) > 4 and fields[1].endswith(wanted):
            return int(fields[4].split(":")[1], 16)
    return None


def wait_for_room(port: int) -> None:
    """Until the receiver on ``port`` has drained its socket below QUEUE_LIMIT_BYTES."""
    end = time.monotonic() + DRAIN_WAIT_S
    while (queued := rx_queue(port)) is not None and queued > QUEUE_LIMIT_BYTES:
        if time.monotonic() > end:
            return
        time.sleep(0.002)


def send_udp(packets, port: int, speed: float = 10.0, start: int = 0, stop: int | None = None) -> int:
    """Send packets[start:stop] to 127.0.0.1:port, paced at ``speed`` times their recorded rate at
    most, and never faster than the receiver reads (see ``wait_for_room``)."""
    chosen = packets[start:stop]
    if not chosen:
        return 0
    t0_log = chosen[0][0]
    t0 = time.monotonic()
    lag = 0.0  # time spent waiting for the receiver: the schedule moves on by as much
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i, (stamp, data) in enumerate(chosen):
            if i % CHECK_EVERY == 0:
                before = time.monotonic()
                wait_for_room(port)
                lag += time.monotonic() - before
            due = t0 + lag + (stamp - t0_log) / speed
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
