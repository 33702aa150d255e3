"""Live links on 127.0.0.1: a real pymavlink sender replays a recorded stream over UDP and TCP;
the source receives all of it in order; the sender stops and restarts and the source recovers."""

from __future__ import annotations

import contextlib
import io
import socket
import threading
import time

from pymavlink import mavutil

from adsmon.sources.adapter import MAVLINK_TYPES
from adsmon.sources.mavlink import LinkEvent, LiveLink

N_MESSAGES = 300


def recorded_stream(shared_logs, n=N_MESSAGES):
    """The first n vehicle messages the adapter reads, from a real ALFA flight, as raw bytes."""
    log = mavutil.mavlink_connection(str(shared_logs / "alfa_2018-07-30-17-36-35.tlog"))
    out = []
    while len(out) < n:
        m = log.recv_match(type=list(MAVLINK_TYPES))
        if m.get_srcSystem() == 1 and m.get_type() != "HEARTBEAT":
            out.append((m.get_type(), bytes(m.get_msgbuf())))
    return out


def free_port(kind=socket.SOCK_DGRAM):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Receiver(threading.Thread):
    """Runs LiveLink.messages() and records what it yields."""

    def __init__(self, link: LiveLink):
        super().__init__(daemon=True)
        self.link = link
        self.items: list = []
        self.stop = threading.Event()

    def run(self):
        for item in self.link.messages(self.stop.is_set):
            self.items.append(item)

    def messages(self):
        return [i for i in self.items if not isinstance(i, LinkEvent) and i.get_type() != "BAD_DATA"]

    def events(self, kind):
        return [i for i in self.items if isinstance(i, LinkEvent) and i.kind == kind]

    def wait_for(self, predicate, timeout=10.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.02)
        return False


def send_udp(stream, port):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i, (_, data) in enumerate(stream):
            s.sendto(data, ("127.0.0.1", port))
            if i % 20 == 19:
                time.sleep(0.002)


def test_udp_link_receives_everything_in_order_and_survives_a_sender_restart(shared_logs):
    stream = recorded_stream(shared_logs)
    port = free_port()
    link = LiveLink(f"udpin:127.0.0.1:{port}", quiet_s=2.0)
    link.open()
    rx = Receiver(link)
    rx.start()
    try:
        send_udp(stream, port)
        assert rx.wait_for(lambda: len(rx.messages()) >= N_MESSAGES)
        got = [(m.get_type(), bytes(m.get_msgbuf())) for m in rx.messages()]
        assert got == stream  # all of it, in order, byte for byte
        # The sender stops: a data_gap is reported; it restarts: messages flow again.
        assert rx.wait_for(lambda: rx.events("data_gap"))
        send_udp(stream[:50], port)
        assert rx.wait_for(lambda: len(rx.messages()) >= N_MESSAGES + 50)
        gap_index = rx.items.index(rx.events("data_gap")[0])
        assert gap_index >= N_MESSAGES  # the gap lies between the two runs
    finally:
        rx.stop.set()
        rx.join(5)
        link.close()


def tcp_server(port, stream, ready: threading.Event, hold_s=0.3):
    """A real pymavlink TCP server (tcpin) that accepts one client, sends the stream, then closes."""
    with contextlib.redirect_stdout(io.StringIO()):
        server = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}")
    ready.set()
    try:
        end = time.monotonic() + 10
        while server.port is None and time.monotonic() < end:  # mavtcpin accepts inside recv()
            with contextlib.redirect_stdout(io.StringIO()):
                server.recv()
            time.sleep(0.01)
        for i, (_, data) in enumerate(stream):
            server.write(data)
            if i % 20 == 19:
                time.sleep(0.002)
        time.sleep(hold_s)
    finally:
        server.close()
        server.listen.close()


def test_tcp_link_receives_everything_and_reconnects_after_the_server_restarts(shared_logs):
    stream = recorded_stream(shared_logs)
    port = free_port(socket.SOCK_STREAM)
    ready = threading.Event()
    first = threading.Thread(target=tcp_server, args=(port, stream, ready), daemon=True)
    first.start()
    assert ready.wait(5)
    link = LiveLink(f"tcp:127.0.0.1:{port}", quiet_s=2.0, reopen_s=0.1)
    rx = Receiver(link)
    rx.start()
    try:
        assert rx.wait_for(lambda: len(rx.messages()) >= N_MESSAGES)
        got = [(m.get_type(), bytes(m.get_msgbuf())) for m in rx.messages()[:N_MESSAGES]]
        assert got == stream
        first.join(5)
        assert rx.wait_for(lambda: rx.events("data_gap"))
        ready.clear()
        second = threading.Thread(target=tcp_server, args=(port, stream[:40], ready), daemon=True)
        second.start()
        assert rx.wait_for(lambda: len(rx.messages()) >= N_MESSAGES + 40, timeout=15)
        assert len(rx.events("reopened")) >= 2  # first open and the reconnect
        second.join(5)
    finally:
        rx.stop.set()
        rx.join(5)
        link.close()
