"""Live latency: a 400 Hz IMU stream over UDP on 127.0.0.1 into ``run_live``.

Prints ``arrival_to_sinks_p99_ms``, the issue's figure: the time from adsmon taking a step's IMU
message off the socket to that step's estimate being handed to the sinks; then the same from the
sender's send (which adds the time a message waits in the socket while the machine runs something
else), and the machine's own scheduling jitter (how late a 0.5 ms sleep wakes) measured in the same
run as the baseline.

The sender is another process replaying a simulated flight at its recorded pace; both use the
same monotonic clock (time.perf_counter). Usage: ``python benches/bench_live.py [--seconds 20]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import adsmon.sources.mavlink as live_source  # noqa: E402
import tests.replay as _replay  # noqa: E402
from adsmon.service import run_live, warm_up  # noqa: E402

RECEIVED: dict[float, float] = {}
_messages = live_source.LiveLink.messages


def _stamped_messages(self, should_stop=lambda: False, idle=False):
    """The link's messages, noting when adsmon got each IMU message from the socket."""
    for item in _messages(self, should_stop, idle):
        if item is not None and getattr(item, "get_type", None) and item.get_type() == "HIGHRES_IMU":
            RECEIVED[round(item.time_usec * 1e-6, 6)] = time.perf_counter()
        yield item


live_source.LiveLink.messages = _stamped_messages
from tests.replay import free_udp_port  # noqa: E402


def sender(packets, imu_times, port, queue) -> None:
    import socket

    sent = {}
    t0_log = packets[0][0]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        t0 = time.perf_counter() + 0.5
        for (stamp, data), t_imu in zip(packets, imu_times):
            delay = t0 + stamp - t0_log - time.perf_counter()
            if delay > 0:
                time.sleep(delay)  # no spinning: the sender must not eat the receiver's core
            s.sendto(data, ("127.0.0.1", port))
            if t_imu is not None:
                sent[t_imu] = time.perf_counter()
    queue.put(sent)


class LatencySink:
    def __init__(self) -> None:
        self.handed: dict[float, float] = {}

    def start(self, info) -> None:
        pass

    def write(self, batch, out) -> None:
        now = time.perf_counter()
        for t in batch.t:
            self.handed[round(float(t), 6)] = now

    def event(self, event) -> None:
        pass

    def close(self, counts) -> None:
        self.counts = counts


def scheduling_jitter(seconds: float = 5.0) -> np.ndarray:
    """The machine's own baseline: how late a 0.5 ms sleep wakes up (ms), with nothing else running."""
    late, end = [], time.perf_counter() + seconds
    while time.perf_counter() < end:
        t0 = time.perf_counter()
        time.sleep(0.0005)
        late.append((time.perf_counter() - t0 - 0.0005) * 1e3)
    return np.array(late)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args()
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "fast.tlog"
        _replay.simulated_tlog(log, args.seconds + 3, 400, 50)
        packets = _replay.tlog_packets(log)
    parser_ = mavlink.MAVLink(None)
    imu_times = []
    for _, data in packets:
        m = parser_.parse_char(data)
        imu_times.append(
            round(m.time_usec * 1e-6, 6) if m is not None and m.get_type() == "HIGHRES_IMU" else None
        )
    warm_up()
    jitter = scheduling_jitter()
    port = free_udp_port()
    sink = LatencySink()
    stop = threading.Event()
    queue: mp.Queue = mp.Queue()
    proc = mp.Process(target=sender, args=(packets, imu_times, port, queue))
    result = {}
    runner = threading.Thread(
        target=lambda: result.update(
            run_live(f"udpin:127.0.0.1:{port}", sinks=[sink], should_stop=stop.is_set, discovery_s=1.0)
        )
    )
    runner.start()
    time.sleep(0.5)
    proc.start()
    sent = queue.get(timeout=args.seconds * 3 + 30)
    proc.join()
    time.sleep(0.5)
    stop.set()
    runner.join()
    # Steps replayed from the discovery buffer wait for discovery by design: leave out the first 2 s.
    t_start = min(sent) + 2.0
    lat = np.array([sink.handed[t] - sent[t] for t in sent if t in sink.handed and t > t_start]) * 1e3
    print(
        f"imu_rate_hz: 400; steps measured: {len(lat)} of {len(sent)} sent; "
        f"received: {result['counts']['imu']}"
    )
    own = np.array(
        [sink.handed[t] - RECEIVED[t] for t in sent if t in sink.handed and t in RECEIVED and t > t_start]
    )
    own *= 1e3
    print(f"arrival_to_sinks_p50_ms: {np.percentile(own, 50):.3f}")
    print(f"arrival_to_sinks_p99_ms: {np.percentile(own, 99):.3f}")
    print(
        f"send_to_sinks_p50_ms: {np.percentile(lat, 50):.3f}; p99 {np.percentile(lat, 99):.3f}; "
        f"max {lat.max():.1f}"
    )
    print(
        f"baseline_wakeup_late_p99_ms: {np.percentile(jitter, 99):.3f}; max {jitter.max():.1f}; "
        f"stalls over 5 ms in {len(jitter)} sleeps: {(jitter > 5).sum()}"
    )
    if args.verbose:
        ts = sorted(t for t in sent if t in sink.handed and t > t_start)
        big = [
            (round(t - t_start, 3), round((sink.handed[t] - sent[t]) * 1e3, 1))
            for t in ts
            if sink.handed[t] - sent[t] > 2e-3
        ]
        print(len(big), big[:40])


if __name__ == "__main__":
    main()
