"""Reliability on a busy machine and on first use: no valid log called corrupt, no stuck parser."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from adsmon.sources import read_log
from adsmon.sources.progress import ParserStalled, ReadProgress, stall_guard

from .conftest import ROOT

SAMPLE = ROOT / "logs" / "b747_perpignan_pitch.tlog"


def test_a_valid_log_read_by_a_starved_process_is_not_called_corrupt():
    """The reader stops itself (SIGSTOP) a few bytes into the file and is left stopped for 9 s:
    longer than the old budget of 5 s + 2 s/MB, as a busy machine would starve it."""
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import os, signal, time\n"
            "from adsmon.sources import read_log\n"
            "stopped = []\n"
            "def stop_once(done, total):\n"
            "    if not stopped:\n"
            "        stopped.append(done)\n"
            "        os.kill(os.getpid(), signal.SIGSTOP)\n"
            "start = time.monotonic()\n"
            f"rec = read_log({str(SAMPLE)!r}, progress=stop_once)\n"
            "print(f'read {len(rec.channels)} {time.monotonic() - start:.1f} {stopped[0]}', flush=True)\n",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _, status = os.waitpid(child.pid, os.WUNTRACED)  # returns once the child has stopped itself
    assert os.WIFSTOPPED(status)
    time.sleep(9.0)
    os.kill(child.pid, signal.SIGCONT)
    out, err = child.communicate(timeout=300)
    assert child.returncode == 0, err
    _, n_channels, seconds, stopped_at = out.split()
    assert int(n_channels) > 0 and float(seconds) >= 9.0
    assert 0 < int(stopped_at) < SAMPLE.stat().st_size  # the stop was inside the read


def test_the_guard_stops_a_parser_that_burns_cpu_without_advancing():
    progress = ReadProgress(1000)
    progress.at(10)
    with pytest.raises(ParserStalled), stall_guard(progress, stall_cpu_s=0.3):
        while True:  # a stuck parser: busy, never reaching a new offset
            pass
    assert progress.furthest == 10


def test_the_guard_stops_a_parser_whose_sampled_offset_only_creeps():
    """A followed file's offset is sampled at the checks: in a stretch a parser loops over, it finds
    new highs by chance (a fuzzed ULog took 8 CPU-s to stop, not 5); a few bytes are no progress."""

    class Looping:  # each check finds the offset a few bytes further on
        offset = 0

        def tell(self):
            self.offset += 7
            return self.offset

    progress = ReadProgress(10**6)
    start = time.thread_time()
    with pytest.raises(ParserStalled), stall_guard(progress, stall_cpu_s=0.3), progress.reading(Looping()):
        while time.thread_time() - start < 5.0:  # busy, as a looping parser is
            pass
    assert time.thread_time() - start < 5.0


def test_the_guard_leaves_a_slow_or_waiting_parser_alone():
    progress = ReadProgress(10**9)
    with stall_guard(progress, stall_cpu_s=0.3):
        time.sleep(1.5)  # the machine is busy elsewhere: no CPU used, no progress, no verdict
        start = time.thread_time()
        offset = 0
        while time.thread_time() - start < 1.0:  # slow but advancing: never stopped
            offset += 1
            progress.at(offset)
    assert progress.furthest == offset


def test_reading_reports_progress_in_bytes_to_the_end():
    seen = []
    read_log(SAMPLE, progress=lambda done, total: seen.append((done, total)))
    size = SAMPLE.stat().st_size
    assert len(seen) > 50 and all(total == size for _, total in seen)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen) and seen[-1] == (size, size)


def test_without_the_shared_logs_their_tests_skip_with_the_reason(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["ADSMON_SHARED_LOGS"] = str(tmp_path / "absent")
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-n",
            "0",  # one process: this test already runs on a worker of the suite
            "-q",
            "-rs",
            "-p",
            "no:cacheprovider",
            "tests/test_sources_real_logs.py",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout[-2000:]  # an ERROR or a failure would make it 1
    assert run.stdout.count("SKIPPED") >= 5 and "needs the real flight logs" in run.stdout
    env["CI"] = "1"  # in CI they must be there: an error, not a skip
    ci = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-n",
            "0",
            "-q",
            "-p",
            "no:cacheprovider",
            "tests/test_sources_real_logs.py",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert ci.returncode != 0


def test_a_ulog_parser_looping_for_ever_is_stopped_in_one_line(shared_logs, tmp_path):
    """A bit-flipped copy of a real ULog on which pyulog seeks back before itself, for ever."""
    import zlib

    import numpy as np

    from adsmon.sources import SourceError

    from .test_sources_bad_input import _mutants

    name = "px4_vtol_cubeorange_ground_airspeed.ulg"
    source = (shared_logs / name).read_bytes()
    mutants = list(_mutants(source, np.random.default_rng(zlib.crc32(name.encode())), 46))
    path = tmp_path / "looping.ulg"
    path.write_bytes(mutants[45])
    with pytest.raises(SourceError, match="parser stopped advancing") as info:
        read_log(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def _analyze_with_stderr(stderr_fd, *args):
    return subprocess.Popen(
        [sys.executable, "-m", "adsmon", "analyze", str(SAMPLE), *args],
        stdout=subprocess.PIPE,
        stderr=stderr_fd,
        cwd=ROOT,
    )


def test_a_ulog_read_costs_the_guard_no_call_per_message(shared_logs):
    """pyulog reads a message at a time: a wrapper counting its reads doubled the read (1.07 ->
    1.8 x pyulog's own parse); the guard takes the offset from the file instead, a few times a second."""
    import adsmon.sources.progress as progress_module

    calls = []

    def count(frame, event, arg):
        if event == "call" and frame.f_code.co_filename == progress_module.__file__:
            calls.append(frame.f_code.co_name)

    path = shared_logs / "px4_fw_ground_airspeed_corrupt_fixture.ulg"
    seen = []
    sys.setprofile(count)
    try:
        recording = read_log(path, progress=lambda done, total: seen.append((done, total)))
    finally:
        sys.setprofile(None)
    assert recording.counts["messages"] > 10_000
    assert "follow" in calls and "read" not in calls, sorted(set(calls))
    size = path.stat().st_size
    assert seen[-1] == (size, size)


def test_a_ulog_read_off_the_main_thread_counts_its_reads_for_the_progress(shared_logs):
    """No guard polls there: the reads are counted as they go, so a progress bar still moves."""
    import threading

    path = shared_logs / "px4_fw_ground_airspeed_corrupt_fixture.ulg"
    seen = []
    reader = threading.Thread(target=lambda: read_log(path, progress=lambda d, t: seen.append(d)))
    reader.start()
    reader.join(300)
    size = path.stat().st_size
    assert len(seen) > 50 and 0 < seen[len(seen) // 2] < size and seen[-1] == size


def test_progress_on_a_terminal_names_each_phase_and_nothing_otherwise(tmp_path):
    import pty

    master, slave = pty.openpty()
    child = _analyze_with_stderr(slave, "--report", str(tmp_path / "r.json"))
    os.close(slave)
    shown = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        shown += chunk
    out, _ = child.communicate(timeout=300)
    os.close(master)
    assert child.returncode == 0
    text = shown.decode(errors="replace")
    phases = [text.find(p) for p in ("reading", "compiling", "filtering")]
    assert all(p >= 0 for p in phases) and phases == sorted(phases), text[-500:]
    assert "100%" in text and "3000/3000" in text  # reading in percent of bytes, filtering in steps
    assert b"alpha probe 1: isolated" in out  # the summary stays on stdout

    piped = _analyze_with_stderr(subprocess.PIPE)
    out, err = piped.communicate(timeout=300)
    assert piped.returncode == 0 and err == b"" and b"alpha probe 1" in out
