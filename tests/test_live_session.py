"""`adsmon run` against real senders on 127.0.0.1: re-ordering, bursts, the vehicle's choice, the
HEARTBEAT on udpout, stopping early, link gaps, viewers that cannot open or die, --serve-web ports.

Every wait is on a condition (a status line on adsmon's stderr, a datagram) with a generous bound;
senders are paced gently so that a busy machine keeps up.
"""

from __future__ import annotations

import functools
import gc
import json
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.parse
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from adsmon.service import analyze_log

from .conftest import ROOT
from .replay import free_udp_port, send_udp, tlog_packets, wait_for_room

LOGS = ROOT / "logs"
ADSMON = [sys.executable, "-m", "adsmon"]
RERUN = str(Path(sys.executable).with_name("rerun"))
START_S = 120.0  # imports and the compiled kernel, on a machine that is fully busy
#: --quiet-after (s) of the runs that wait for the quiet after the data: above a busy machine's
#: stall of the sender, which a shorter one took for the end of the data or a link gap.
QUIET_S = "2"


class Adsmon:
    """``adsmon run`` in a subprocess; its stderr lines collected as they come."""

    def __init__(self, *args: str, env: dict | None = None) -> None:
        self.proc = subprocess.Popen(
            [*ADSMON, "run", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, text: str, timeout: float = START_S, count: int = 1) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if sum(text in line for line in self.lines) >= count:
                return True
            if self.proc.poll() is not None:
                self._reader.join(5)
                return sum(text in line for line in self.lines) >= count
            time.sleep(0.05)
        return False

    def stop(self, sig=signal.SIGTERM, timeout: float = 60.0) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        out, _ = self.proc.communicate(timeout=timeout)
        self._reader.join(5)
        return out

    def kill(self) -> None:
        """After a failure: SIGTERM first (so that a --serve-web server is stopped), then SIGKILL."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()


def run_and_send(packets, tmp_path, *extra, speed=40.0, sender=None, name="live"):
    """Start adsmon on a UDP port, send, wait for the quiet after the data, stop; the report."""
    port = free_udp_port()
    report = tmp_path / f"{name}.json"
    run = Adsmon(f"udpin:127.0.0.1:{port}", "--report", str(report), "--quiet-after", QUIET_S, *extra)
    try:
        assert run.wait_line("listening on"), run.lines
        (sender or send_udp)(packets, port, speed=speed)
        assert run.wait_line("data_gap"), run.lines  # everything received has been read
        run.stop()
    finally:
        run.kill()
    assert run.proc.returncode == 0, run.lines
    return json.loads(report.read_text()), run


@functools.cache
def offline_report(log: Path) -> dict:
    """``analyze`` of a log, once per test session (the comparisons need it often)."""
    return analyze_log(log)


def isolations(report):
    return [
        (e["variable"], e["probe"], e["t"])
        for e in report["events"]
        if e["kind"] in ("isolated", "readmitted")
    ]


def write_tlog(path: Path, packets) -> None:
    """A .tlog (8-byte big-endian microsecond stamp before each packet) of these packets in this order."""
    with open(path, "wb") as f:
        for stamp, data in packets:
            f.write(struct.pack(">Q", int(stamp * 1e6)) + data)


# -- order ---------------------------------------------------------------------------------------
def test_out_of_order_udp_is_put_back_in_order_live_as_offline(tmp_path):
    """Messages shuffled within 0.1-0.3 s windows: live keeps every step, as `analyze` on the same bytes."""
    packets = tlog_packets(LOGS / "b747_table1-2.tlog")
    rng = random.Random(3)
    shuffled, i = [], 0
    while i < len(packets):
        window = rng.uniform(0.1, 0.3)
        j = i
        while j < len(packets) and packets[j][0] - packets[i][0] < window:
            j += 1
        block = packets[i : max(j, i + 1)]
        order = [data for _, data in block]
        rng.shuffle(order)
        # Sent in the shuffled order, each at its slot's time (the link re-ordered them).
        shuffled += [(stamp, data) for (stamp, _), data in zip(block, order)]
        i = max(j, i + 1)
    offline_log = tmp_path / "shuffled.tlog"
    write_tlog(offline_log, shuffled)
    offline = analyze_log(offline_log)
    live, _ = run_and_send(shuffled, tmp_path)
    assert offline["counts"]["imu"] >= 2990  # offline re-orders them
    assert live["counts"].get("dropped_imu_late", 0) == 0
    assert live["counts"].get("reordered_imu", 0) > 100
    assert live["counts"]["imu"] >= offline["counts"]["imu"] - 15  # a busy machine may drop a datagram
    assert isolations(live) == isolations(offline)


def bursts(packets, port, speed=5.0, burst_s=0.5):
    """Each ``burst_s`` of the log sent at once, then a pause (a link that buffers and bursts).
    A burst is sent only once the receiver has room for it (a full socket would lose datagrams)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        start = 0
        while start < len(packets):
            end = start
            while end < len(packets) and packets[end][0] - packets[start][0] < burst_s:
                end += 1
            wait_for_room(port)
            for _, data in packets[start:end]:
                s.sendto(data, ("127.0.0.1", port))
            time.sleep(burst_s / speed)
            start = end


def test_bursty_link_loses_no_attitude(tmp_path):
    log = LOGS / "b747_table1-2.tlog"
    offline = offline_report(log)
    live, _ = run_and_send(tlog_packets(log), tmp_path, sender=bursts)
    assert offline["counts"].get("dropped_attitude_superseded", 0) == 0
    assert live["counts"].get("dropped_attitude_superseded", 0) == 0
    assert live["counts"].get("dropped_air_superseded", 0) == offline["counts"].get(
        "dropped_air_superseded", 0
    )
    assert isolations(live) == isolations(offline)


# -- the vehicle ------------------------------------------------------------------------------------
def as_system(packets, system: int, heartbeat_type: int | None = None):
    """The same messages re-encoded as another system (HEARTBEAT's type replaced if given)."""
    enc = mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)
    parser = mavlink2.MAVLink(None)
    out = []
    for stamp, data in packets:
        msg = parser.parse_char(data)
        if heartbeat_type is not None and msg.get_type() == "HEARTBEAT":
            msg.type = heartbeat_type
        out.append((stamp, bytes(msg.pack(enc))))
        enc.seq = (enc.seq + 1) % 256
    return out


def merged(first, second, second_after_s: float):
    """Two streams on one link, the second starting ``second_after_s`` after the first."""
    a = [(s - first[0][0], d) for s, d in first]
    b = [(s - second[0][0] + second_after_s, d) for s, d in second]
    return sorted(a + b, key=lambda p: p[0])


def test_the_vehicle_is_chosen_by_its_heartbeat_not_by_who_speaks_first(tmp_path):
    """A ground station (GCS HEARTBEAT) sending IMU/ATTITUDE 4 s before the vehicle does not take over."""
    vehicle = tlog_packets(LOGS / "b747_table1-2.tlog")
    impostor = as_system(tlog_packets(LOGS / "b747_pitch_nofault.tlog")[:6000], 2, heartbeat_type=6)
    live, run = run_and_send(merged(impostor, vehicle, 4.0), tmp_path)
    offline = offline_report(LOGS / "b747_table1-2.tlog")
    assert isolations(live) == isolations(offline)
    assert live["counts"]["source_other_system"] > 1000
    assert any("vehicle: MAVLink system 1" in n for n in live["notes"])
    senders = [e for e in live["events"] if e["kind"] == "other_sender"]
    assert len(senders) == 1 and "system 2" in senders[0]["detail"]
    assert sum("system 2 also sends" in line for line in run.lines) == 1  # said once


def test_system_id_option_picks_the_vehicle(tmp_path):
    """Two aircraft on the link: without --system-id the first announced; with it, the one asked for."""
    vehicle = tlog_packets(LOGS / "b747_table1-2.tlog")
    other = as_system(tlog_packets(LOGS / "b747_pitch_nofault.tlog")[:6000], 2)
    live, _ = run_and_send(merged(other, vehicle, 4.0), tmp_path, "--system-id", "1")
    assert isolations(live) == isolations(offline_report(LOGS / "b747_table1-2.tlog"))
    assert any("--system-id 1" in n for n in live["notes"])


# -- datagrams --------------------------------------------------------------------------------------
def test_junk_in_one_datagram_does_not_eat_the_next(shared_logs):
    """A datagram cut short (a header promising more bytes) before every fifth valid one."""
    from .test_sources_live import Receiver, recorded_stream

    stream = recorded_stream(shared_logs)
    port = free_udp_port()
    from adsmon.sources.mavlink import LiveLink

    link = LiveLink(f"udpin:127.0.0.1:{port}", quiet_s=5.0)
    link.open()
    rx = Receiver(link)
    rx.start()
    junk = 0
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i, (_, data) in enumerate(stream):
                if i % 5 == 0:
                    s.sendto(data[:9], ("127.0.0.1", port))  # a MAVLink 2 header, no payload
                    junk += 1
                s.sendto(data, ("127.0.0.1", port))
                if i % 20 == 19:
                    time.sleep(0.005)
        assert rx.wait_for(lambda: len(rx.messages()) >= len(stream), timeout=30)
        got = [(m.get_type(), bytes(m.get_msgbuf())) for m in rx.messages()]
        assert got == stream  # every valid datagram, in order, byte for byte
        assert rx.wait_for(lambda: link.counts.get("bad_datagrams") == junk)
        bad = [i for i in rx.items if getattr(i, "get_type", lambda: "")() == "BAD_DATA"]
        assert len(bad) == junk
    finally:
        rx.stop.set()
        rx.join(5)
        link.close()


def test_udpout_sends_a_gcs_heartbeat_and_monitors_the_peer_that_answers(tmp_path):
    """A peer that waits to be spoken to (MAVProxy's --out=udpin:) hears adsmon, then sends the flight."""
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(START_S)
    port = peer.getsockname()[1]
    report = tmp_path / "out.json"
    run = Adsmon(f"udpout:127.0.0.1:{port}", "--report", str(report), "--quiet-after", QUIET_S)
    try:
        data, address = peer.recvfrom(512)
        msg = mavlink2.MAVLink(None).parse_char(data)
        assert msg.get_type() == "HEARTBEAT"
        assert msg.type == mavutil.mavlink.MAV_TYPE_GCS
        assert msg.get_srcSystem() not in (0, 255) and msg.get_srcComponent() != 0
        packets = tlog_packets(LOGS / "b747_table1-2.tlog")[:8000]
        t0, start = packets[0][0], time.monotonic()
        for i, (stamp, data) in enumerate(packets):
            if i % 16 == 0:
                waited = time.monotonic()
                wait_for_room(address[1])  # adsmon's socket never left to fill up
                start += time.monotonic() - waited
            delay = start + (stamp - t0) / 20.0 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            peer.sendto(data, address)
        assert run.wait_line("data_gap"), run.lines
        run.stop()
    finally:
        run.kill()
        peer.close()
    live = json.loads(report.read_text())
    assert run.proc.returncode == 0
    assert live["counts"]["imu"] > 900 and live["counts"]["link_heartbeats_sent"] >= 1


# -- stopping, gaps ----------------------------------------------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_before_monitoring_writes_the_report_and_exits_0(tmp_path, sig):
    port = free_udp_port()
    report = tmp_path / "early.json"
    run = Adsmon(f"udpin:127.0.0.1:{port}", "--report", str(report))
    try:
        assert run.wait_line("listening on"), run.lines
        run.stop(sig)
    finally:
        run.kill()
    assert run.proc.returncode == 0, run.lines
    early = json.loads(report.read_text())
    assert early["counts"]["imu"] == 0 and early["monitored"] == []
    assert any("stopped before monitoring began" in n for n in early["notes"])


def test_link_gaps_do_not_count_the_quiet_before_the_first_data(tmp_path):
    port = free_udp_port()
    report = tmp_path / "gaps.json"
    run = Adsmon(f"udpin:127.0.0.1:{port}", "--report", str(report), "--quiet-after", QUIET_S)
    try:
        assert run.wait_line("nothing received yet"), run.lines  # the quiet before the data
        send_udp(tlog_packets(LOGS / "b747_table1-2.tlog")[:6000], port, speed=20.0)
        assert run.wait_line("data_gap"), run.lines
        run.stop()
    finally:
        run.kill()
    live = json.loads(report.read_text())
    gaps = [e for e in live["events"] if e["kind"] == "data_gap" and e.get("detail")]
    assert live["counts"]["link_gaps"] == len(gaps) == 1


def test_a_failing_session_still_closes_the_link_and_restores_the_gc(tmp_path):
    from adsmon.live import LiveOptions, LiveSession

    class Broken:
        def start(self, info):
            pass

        def write(self, batch, out):
            raise RuntimeError("sink broke")

        def event(self, event):
            pass

        def close(self, counts):
            pass

    port = free_udp_port()
    threshold, frozen = gc.get_threshold(), gc.get_freeze_count()
    statuses: list[str] = []
    session = LiveSession(
        f"udpin:127.0.0.1:{port}", sinks=[Broken()], live=LiveOptions(quiet_s=1.0), on_status=statuses.append
    )
    sender = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from tests.replay import tlog_packets, send_udp\n"
            "while not sys.stdin.readline(): time.sleep(0.05)\n"
            f"send_udp(tlog_packets('{LOGS / 'b747_table1-2.tlog'}')[:4000], {port}, speed=5.0)\n",
        ],
        stdin=subprocess.PIPE,
        cwd=ROOT,
        text=True,
    )
    try:

        def go():
            while not statuses:
                time.sleep(0.05)
            sender.stdin.write("go\n")
            sender.stdin.flush()

        threading.Thread(target=go, daemon=True).start()
        end = time.monotonic() + START_S
        with pytest.raises(RuntimeError, match="sink broke"):
            session.run(lambda: time.monotonic() > end)
    finally:
        sender.kill()
        sender.communicate()
    assert gc.get_threshold() == threshold and gc.get_freeze_count() == frozen
    assert session.link.connection_object is None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # the link's socket is closed


# -- viewers -------------------------------------------------------------------------------------------
def rrd_ok(path: Path) -> bool:
    done = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True)
    return done.returncode == 0


def test_spawn_without_a_display_or_the_venv_on_path_does_not_stop_the_run(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PATH"] = "/usr/bin:/bin"  # not the virtual environment's bin
    rrd = tmp_path / "spawn.rrd"
    port = free_udp_port()
    report = tmp_path / "spawn.json"
    run = Adsmon(
        f"udpin:127.0.0.1:{port}",
        "--spawn",
        "--save",
        str(rrd),
        "--report",
        str(report),
        "--quiet-after",
        QUIET_S,
        env=env,
    )
    try:
        assert run.wait_line("listening on"), run.lines
        send_udp(tlog_packets(LOGS / "b747_table1-2.tlog")[:8000], port, speed=20.0)
        assert run.wait_line("data_gap"), run.lines
        # Whether a viewer with no display dies at once, or only later, depends on the machine: the
        # run must go on and end cleanly either way, and say a loss at most once.
        run.wait_line("Rerun viewer unavailable", timeout=20.0)
        run.stop()
    finally:
        run.kill()
    assert run.proc.returncode == 0, run.lines
    assert sum("Rerun viewer unavailable" in line for line in run.lines) <= 1
    assert json.loads(report.read_text())["counts"]["imu"] > 900
    assert rrd_ok(rrd)


def test_a_viewer_dying_under_connect_does_not_stop_the_run(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        grpc = s.getsockname()[1]
    viewer = subprocess.Popen(
        [RERUN, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(grpc)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the rerun wrapper and the server binary it starts, killed together
    )

    def kill_viewer():
        if viewer.poll() is None:
            os.killpg(viewer.pid, signal.SIGKILL)
        viewer.wait()

    port = free_udp_port()
    report, rrd = tmp_path / "c.json", tmp_path / "c.rrd"
    run = Adsmon(
        f"udpin:127.0.0.1:{port}",
        "--connect",
        f"rerun+http://127.0.0.1:{grpc}/proxy",
        "--save",
        str(rrd),
        "--report",
        str(report),
        "--quiet-after",
        QUIET_S,
    )
    try:
        assert run.wait_line("listening on"), run.lines
        packets = tlog_packets(LOGS / "b747_table1-2.tlog")
        send_udp(packets, port, speed=20.0, stop=6000)
        assert run.wait_line("monitoring"), run.lines
        kill_viewer()
        send_udp(packets, port, speed=5.0, start=6000)
        assert run.wait_line("data_gap"), run.lines
        run.stop()
    finally:
        run.kill()
        kill_viewer()
    assert run.proc.returncode == 0, run.lines
    assert sum("Rerun viewer unavailable" in line for line in run.lines) == 1
    live = json.loads(report.read_text())
    assert live["counts"]["imu"] > 2900 and isolations(live) == isolations(
        offline_report(LOGS / "b747_table1-2.tlog")
    )
    assert rrd_ok(rrd)


def test_two_serve_web_runs_do_not_collide(tmp_path):
    packets = tlog_packets(LOGS / "b747_pitch_nofault.tlog")[:4000]
    runs, ports = [], []
    try:
        for k in range(2):
            port = free_udp_port()
            ports.append(port)
            runs.append(
                Adsmon(f"udpin:127.0.0.1:{port}", "--serve-web", "--report", str(tmp_path / f"w{k}.json"))
            )
        for run, port in zip(runs, ports):
            assert run.wait_line("listening on"), run.lines
            send_udp(packets, port, speed=10.0)
            assert run.wait_line("web viewer: http://127.0.0.1:"), run.lines
        urls = [web_viewer_ports(r.lines) for r in runs]
        assert len({*urls[0], *urls[1]}) == 4  # four different ports
        for p in (port for pair in urls for port in pair):  # both pages and both servers listen
            end = time.monotonic() + 60
            while time.monotonic() < end and not _accepts(p):
                time.sleep(0.2)
            assert _accepts(p)
        for run in runs:
            run.stop()
    finally:
        for run in runs:
            run.kill()
    assert all(r.proc.returncode == 0 for r in runs)
    assert not any("Rerun viewer unavailable" in line for r in runs for line in r.lines)


def web_viewer_ports(lines: list[str]) -> tuple[int, int]:
    """(web page, gRPC) ports from adsmon's "web viewer: http://HOST:PORT/?url=..." line."""
    url = next(line for line in lines if "web viewer:" in line).split("web viewer: ")[1]
    page = urllib.parse.urlparse(url)
    grpc = urllib.parse.urlparse(urllib.parse.parse_qs(page.query)["url"][0])
    return page.port, grpc.port


def _accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


# -- the proxy --------------------------------------------------------------------------------------
def test_proxy_sends_true_airspeed_not_vfr_hud_eas():
    """No AIRSPEED_AUTOCAL: the TASn probes are the EAS converted with the ISA at the altitude."""
    from adsmon.core.assemble import isa_eas_to_tas
    from fault_injector.proxy import run_proxy
    from fault_injector.triplex import TriplexConfig

    in_port = free_udp_port()
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out.bind(("127.0.0.1", 0))
    out.settimeout(0.2)
    stop = threading.Event()
    stats: dict = {}
    proxy = threading.Thread(
        target=lambda: stats.update(
            run_proxy(
                f"udpin:127.0.0.1:{in_port}",
                f"udpout:127.0.0.1:{out.getsockname()[1]}",
                [],
                1,
                TriplexConfig(n_probes=3),
                should_stop=stop.is_set,
            )
        ),
        daemon=True,
    )
    proxy.start()
    enc = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    eas, altitude_m = 151.0, 10000.0
    tas_values: list[float] = []
    parser = mavlink2.MAVLink(None)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            end = time.monotonic() + 60
            k = 0
            while time.monotonic() < end and len(tas_values) < 30:
                k += 1
                s.sendto(
                    enc.global_position_int_encode(k * 100, 0, 0, int(altitude_m * 1000), 0, 0, 0, 0, 0).pack(
                        enc
                    ),
                    ("127.0.0.1", in_port),
                )
                s.sendto(
                    enc.vfr_hud_encode(eas, 240.0, 0, 50, float(altitude_m), 0.0).pack(enc),
                    ("127.0.0.1", in_port),
                )
                try:
                    while True:
                        data = out.recv(512)
                        for m in parser.parse_buffer(data) or []:
                            if m.get_type() == "NAMED_VALUE_FLOAT" and m.name.startswith("TAS"):
                                tas_values.append(m.value)
                except TimeoutError:
                    pass
    finally:
        stop.set()
        proxy.join(10)
        out.close()
    expected = eas * float(isa_eas_to_tas(altitude_m))
    assert len(tas_values) >= 30
    assert abs(sorted(tas_values)[len(tas_values) // 2] - expected) < 0.05 * expected  # not ~151


# -- the parts, without sockets ----------------------------------------------------------------------
def test_reorder_buffer_passes_samples_on_in_time_order_and_counts_late_ones():
    from adsmon.core.recording import ChannelCollector
    from adsmon.live import ReorderBuffer

    out = ChannelCollector()
    buffer = ReorderBuffer(out, window_s=1.0)
    times = [0.0, 0.3, 0.1, 0.2, 0.6, 0.5, 1.4, 1.2, 2.5, 0.9, 0.2]  # 0.2 at the end: 2.3 s behind
    for t in times:
        buffer.add("imu", "RAW_IMU[0]", t, (0.0,) * 6)
    buffer.flush()
    (channel,) = out.channels()
    assert list(channel.t) == [0.0, 0.1, 0.2, 0.3, 0.5, 0.6, 1.2, 1.4, 2.5]
    assert buffer.counts == {"reordered_imu": 4, "dropped_imu_late": 2}  # 0.9 and the last 0.2


def heartbeat(system: int, mav_type: int):
    enc = mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)
    packet = enc.heartbeat_encode(mav_type, 3, 0, 0, 4, 3).pack(enc)
    return mavlink2.MAVLink(None).parse_char(packet)


def attitude(system: int, t_s: float):
    enc = mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)
    packet = enc.attitude_encode(int(t_s * 1000), 0, 0, 0, 0, 0, 0).pack(enc)
    return mavlink2.MAVLink(None).parse_char(packet)


def test_vehicle_chooser_takes_the_aircraft_a_given_id_or_falls_back_to_a_silent_sender():
    from adsmon.live import VehicleChooser

    by_heartbeat = VehicleChooser()
    for m in (heartbeat(2, mavutil.mavlink.MAV_TYPE_GCS), attitude(2, 1.0), attitude(2, 9.0)):
        by_heartbeat.observe(m)
    assert by_heartbeat.choose() is None  # a GCS is never the vehicle, however long it talks
    by_heartbeat.observe(heartbeat(1, mavutil.mavlink.MAV_TYPE_FIXED_WING))
    assert by_heartbeat.choose() == 1 and "HEARTBEAT" in by_heartbeat.how
    assert VehicleChooser(system_id=7).choose() == 7
    silent = VehicleChooser(wait_s=3.0)
    silent.observe(attitude(4, 10.0))
    silent.observe(attitude(4, 12.0))
    assert silent.choose() is None  # still waiting for a HEARTBEAT
    silent.observe(attitude(4, 13.5))
    assert silent.choose() == 4 and silent.chosen_without_heartbeat


def test_close_joins_its_threads_inside_rerun_and_names_those_a_hung_viewer_blocks(tmp_path, monkeypatch):
    # A thread inside Rerun's native code that returns while the interpreter finalizes aborts the
    # process ("terminate called without an active exception", exit -6). A viewer that accepts the
    # connection and never answers blocks Rerun's calls for good: close() names what it could not join.
    import rerun as rr

    import adsmon.sinks.rerun as rerun_sink
    from adsmon.core.config import EngineConfig
    from adsmon.core.types import ProbeLayout
    from adsmon.sinks import RunInfo

    monkeypatch.setattr(rerun_sink, "VIEWER_START_S", 2.0)
    monkeypatch.setattr(rerun_sink, "VIEWER_JOIN_S", 1.0)
    hung = socket.socket()
    hung.bind(("127.0.0.1", 0))
    hung.listen(16)
    url = f"rerun+http://127.0.0.1:{hung.getsockname()[1]}/proxy"
    before = set(threading.enumerate())
    notices: list[str] = []
    sink = rerun_sink.RerunSink(
        save=str(tmp_path / "v.rrd"), connect=url, live=True, on_notice=notices.append
    )
    try:
        labels = {v: [f"{v} {p}" for p in (1, 2, 3)] for v in ("tas", "alpha", "beta")}
        sink.start(
            RunInfo(source="test", layout=ProbeLayout((3, 3, 3)), probe_labels=labels, config=EngineConfig())
        )
        for k in range(200):
            sink._set_time(0.01 * k)
            sink._log("tas/probe1", rr.Scalars([100.0 + k]))
        sink.close({})
        new = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        assert new and sorted(t.name for t in new) == sorted(sink.blocked_threads())
    finally:
        hung.close()  # the viewer's end goes away: the blocked calls fail and return
    for t in new:
        t.join(60.0)
    assert not sink.blocked_threads()
    assert sum("Rerun viewer unavailable" in n for n in notices) == 1
    assert rrd_ok(tmp_path / "v.rrd")


def test_the_command_line_ends_past_a_blocked_viewer_with_its_exit_code_and_its_output():
    code = (
        "from adsmon.cli import end_past_blocked_viewer\n"
        "class Blocked:\n"
        "    def blocked_threads(self): return ['Thread-1 (_quiet_disconnect)']\n"
        "print('summary', end='')\n"
        "end_past_blocked_viewer([object()], 0)\n"
        "end_past_blocked_viewer([Blocked()], 3)\n"
        "print('not reached')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stdout) == (3, "summary")
