"""Fleets on a real Dask cluster: a scheduler and two workers started as separate processes with
Dask's own commands, on 127.0.0.1. The same reports as the local path; a worker killed mid-run
loses nothing; a hung log times out, a log that kills its worker is given up, the rest goes on."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from distributed import Client

from adsmon.evaluate import Campaign, run_campaign
from adsmon.fleet import FleetSettings, run_campaign_on, run_fleet
from adsmon.fleet.cluster import cluster_client, running_tasks
from adsmon.fleet.tasks import ClusterError

from .conftest import ROOT, SHARED_LOGS

LOGS = ROOT / "logs"
ADSMON = [sys.executable, "-m", "adsmon"]
DASK = str(Path(sys.executable).with_name("dask"))
ALFA = SHARED_LOGS / "alfa_2018-07-30-16-39-00_3_nofailure.tlog"
#: Generous: the machine may be busy; nothing here waits this long unless something is wrong.
WAIT_S = 240


class DaskCluster:
    """``dask scheduler`` and ``dask worker`` processes, each in its own process group."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.scheduler_file = folder / "scheduler.json"
        env = dict(os.environ)
        # Tried on 2 workers before it is given up (the default 4 makes the crash test slower);
        # one task per worker thread, so that no queued task is a suspect of a worker's death.
        env["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] = "1"
        env["DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION"] = "1.0"
        self.env = env
        self.scheduler = self._start(
            [
                DASK,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--dashboard-address",
                "127.0.0.1:0",
                "--scheduler-file",
                str(self.scheduler_file),
            ],
            "scheduler",
        )
        self.workers: list[subprocess.Popen] = []
        deadline = time.monotonic() + WAIT_S
        while not self.scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.client = Client(scheduler_file=str(self.scheduler_file), set_as_default=False, timeout=WAIT_S)
        self.address = self.client.scheduler.address

    def _start(self, command: list[str], name: str) -> subprocess.Popen:
        log = open(self.folder / f"{name}.log", "ab")  # noqa: SIM115 - the process holds it
        return subprocess.Popen(command, stdout=log, stderr=log, env=self.env, start_new_session=True)

    def add_worker(self) -> subprocess.Popen:
        n = len(self.workers)
        command = [DASK, "worker", "--scheduler-file", str(self.scheduler_file), "--nworkers", "1"]
        command += ["--nthreads", "1", "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"]
        worker = self._start(command, f"worker{n}")
        self.workers.append(worker)
        return worker

    def alive_workers(self) -> list[subprocess.Popen]:
        return [w for w in self.workers if w.poll() is None]

    def wait_for_workers(self, n: int) -> None:
        self.client.wait_for_workers(n, timeout=WAIT_S)

    def executing(self) -> dict[str, dict[str, float]]:
        """adsmon's tasks executing per worker address (what the timeout watchdog sees too)."""
        answers = self.client.run(running_tasks, on_error="return")
        return {w: a for w, a in answers.items() if isinstance(a, dict)}

    def close(self) -> None:
        self.client.close()
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in [*self.workers, self.scheduler]:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = DaskCluster(tmp_path_factory.mktemp("dask"))
    try:
        c.add_worker()
        c.add_worker()
        c.wait_for_workers(2)
        yield c
    finally:
        c.close()


def listening(pids: list[int]) -> set[str]:
    """The addresses these processes (and their children) listen on."""
    found = set()
    for pid in pids:
        parent = psutil.Process(pid)
        for p in [parent, *parent.children(recursive=True)]:
            found |= {c.laddr.ip for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}
    return found


def report_files(folder: Path) -> list[tuple[str, bytes]]:
    return sorted((p.name, p.read_bytes()) for p in folder.glob("*.report.json"))


def test_the_scheduler_and_workers_the_tests_start_listen_only_on_localhost(cluster):
    addresses = listening([cluster.scheduler.pid] + [w.pid for w in cluster.alive_workers()])
    assert addresses == {"127.0.0.1"}


def listening_sockets(pid: int) -> set[tuple[str, int]]:
    parent = psutil.Process(pid)
    return {
        (c.laddr.ip, c.laddr.port)
        for p in [parent, *parent.children(recursive=True)]
        for c in p.net_connections(kind="inet")
        if c.status == psutil.CONN_LISTEN
    }


def test_a_cluster_adsmon_starts_binds_to_localhost():
    before = listening_sockets(os.getpid())  # what other tests of this process left open
    with cluster_client("local", workers=1) as client:
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert client.dashboard_link.startswith("http://127.0.0.1:")
        worker = next(iter(client.scheduler_info()["workers"]))
        assert worker.startswith("tcp://127.0.0.1:")
        opened = listening_sockets(os.getpid()) - before
        assert len(opened) >= 4  # scheduler, dashboard, nanny, worker (and the worker's HTTP port)
        assert {ip for ip, _ in opened} == {"127.0.0.1"}


def _held_results(dask_worker) -> int:
    return len(dask_worker.data)


def _profiling(dask_worker) -> bool:
    import dask

    return dask.config.get("distributed.worker.profile.enabled")


def test_a_worker_lets_each_result_go_once_the_client_has_it():
    """A fleet run's results do not pile up in its workers (their memory stays flat), and the
    workers of a cluster adsmon starts run without Dask's profiler, whose history grows."""
    from adsmon.fleet import LogJob
    from adsmon.fleet.cluster import run_logs

    jobs = [LogJob(str(p)) for p in sorted(LOGS.glob("*.tlog"))[:4]]
    with cluster_client("local", workers=1) as client:
        assert set(client.run(_profiling).values()) == {False}
        outcomes = run_logs(client, jobs)
        for _ in jobs[:-1]:
            assert next(outcomes)[1].report is not None
        assert next(outcomes)[1].report is not None  # the last: the run is still open
        deadline = time.monotonic() + 60
        while sum(client.run(_held_results).values()) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert sum(client.run(_held_results).values()) == 0
        outcomes.close()


def test_same_reports_as_local_and_a_worker_killed_mid_run_loses_nothing(cluster, tmp_path):
    """Byte for byte the local path's reports, though a worker is killed while it runs a log."""
    logs = [str(p) for p in sorted(LOGS.glob("*.tlog"))] + [ALFA.as_uri()]  # a file:// URL too
    local = run_fleet(logs, report_dir=tmp_path / "local")
    assert not [o.error for o in local.outcomes if o.error]

    on_cluster = subprocess.Popen(
        [*ADSMON, "analyze", *logs, "--scheduler", cluster.address, "--report", str(tmp_path / "cluster")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    doomed = cluster.alive_workers()[0]
    doomed_address = next(a for a, pid in cluster.client.run(os.getpid).items() if pid in child_pids(doomed))
    killed_during = None
    deadline = time.monotonic() + WAIT_S
    while killed_during is None and on_cluster.poll() is None and time.monotonic() < deadline:
        running = cluster.executing().get(doomed_address, {})
        if running:
            os.killpg(doomed.pid, signal.SIGKILL)  # the nanny and its worker: gone for good
            killed_during = next(iter(running))
        time.sleep(0.05)
    out, err = on_cluster.communicate(timeout=WAIT_S)
    assert killed_during is not None, "the run ended before a worker could be killed in a task"
    assert on_cluster.returncode == 0, err
    assert report_files(tmp_path / "cluster") == report_files(tmp_path / "local")
    assert len(report_files(tmp_path / "local")) == len(logs)
    cluster.add_worker()  # back to two for the next test


def child_pids(process: subprocess.Popen) -> set[int]:
    parent = psutil.Process(process.pid)
    return {parent.pid, *(c.pid for c in parent.children(recursive=True))}


def test_a_hung_log_times_out_and_a_log_that_kills_its_worker_is_given_up(cluster, tmp_path):
    """A log that never finishes reading (a FIFO nobody writes: a stuck mount) and one whose task
    kills its worker each time (here the test kills it) are reported in one line each; the rest
    is analysed."""
    cluster.wait_for_workers(2)
    hangs = tmp_path / "hangs.tlog"
    os.mkfifo(hangs)
    crashes = tmp_path / "crashes.tlog"
    crashes.symlink_to(LOGS / "b747_table1-1.tlog")
    fine = LOGS / "b747_table1-2.tlog"
    run = subprocess.Popen(
        [*ADSMON, "analyze", str(hangs), str(crashes), str(fine), "--scheduler", cluster.address]
        + ["--task-timeout", "20", "--report", str(tmp_path / "reports")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    kills = 0
    deadline = time.monotonic() + WAIT_S
    while run.poll() is None and time.monotonic() < deadline:
        for address, running in cluster.executing().items():
            if any("crashes.tlog" in key for key in running):
                pid = cluster.client.run(os.getpid, workers=[address], on_error="return").get(address)
                if isinstance(pid, int):
                    os.kill(pid, signal.SIGKILL)  # the worker process; its nanny starts another
                    kills += 1
        time.sleep(0.05)
    out, err = run.communicate(timeout=WAIT_S)
    assert run.returncode == 2, err
    lines = {line.split()[0]: line for line in out.splitlines()[1:]}
    assert "ran over 20 s (the task timeout)" in lines["hangs.tlog"]
    assert "2 workers died running it" in lines["crashes.tlog"]
    assert lines["b747_table1-2.tlog"].endswith("beta1 beta2")
    assert [p.name for p in (tmp_path / "reports").iterdir()] == ["b747_table1-2.report.json"]
    # Two deaths give it up (the line above, from the scheduler's count). On a busy machine this
    # loop once killed three workers (CI, session 22; most likely one that still reported the task
    # running as the scheduler gave it up): how many it kills is the test's timing.
    assert kills >= 2
    assert "Traceback" not in err


def test_the_campaign_on_the_cluster_gives_the_local_rows(cluster, shared_logs):
    """``evaluate --scheduler``: one task per flight and scenario, the same rows as one process."""
    campaign = Campaign(
        scenarios=("table1-1", "none"),
        seeds=(1,),
        aircraft=(),
        real_logs=(str(ALFA),),
        methods=("adaptive-ekf", "median-voter"),
        workers=1,
    )
    local = run_campaign(campaign)
    remote = run_campaign_on(campaign, FleetSettings(scheduler=cluster.address))
    assert [json.dumps(r.summary(), sort_keys=True) for r in remote] == [
        json.dumps(r.summary(), sort_keys=True) for r in local
    ]


def test_an_unreachable_scheduler_is_one_line():
    with pytest.raises(ClusterError, match=r"^--scheduler tcp://127.0.0.1:9: cannot reach") as caught:
        settings = FleetSettings("tcp://127.0.0.1:9", connect_timeout_s=2)
        run_fleet([LOGS / "b747_table1-1.tlog"], settings=settings)
    assert "\n" not in str(caught.value)
    done = subprocess.run(
        [*ADSMON, "analyze", str(LOGS / "b747_table1-1.tlog"), "--scheduler", "nonsense::"],
        capture_output=True,
        text=True,
        timeout=WAIT_S,
    )
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr  # nothing at exit either
    assert "not a scheduler address" in done.stderr


def test_a_log_by_url_is_opened_by_the_worker_and_named_by_its_url():
    """A protocol the readers cannot open themselves: the worker copies the bytes (fsspec's own
    in-memory filesystem here), the report names the URL, the findings are the local file's."""
    import fsspec

    memory = fsspec.filesystem("memory")
    memory.pipe("/fleet/b747_table1-2.tlog", (LOGS / "b747_table1-2.tlog").read_bytes())
    url = "memory:///fleet/b747_table1-2.tlog"  # fsspec's own spelling of the file it lists
    by_url = run_fleet(["memory://fleet/"], settings=FleetSettings(workers=1)).outcomes
    local = run_fleet([LOGS / "b747_table1-2.tlog"], settings=FleetSettings(workers=1)).outcomes
    assert [o.source for o in by_url] == [url]
    assert by_url[0].report["source"] == url
    assert by_url[0].report["events"] == local[0].report["events"]


def test_a_protocol_whose_package_is_missing_is_one_line(tmp_path):
    pytest.importorskip("fsspec")
    if __import__("importlib").util.find_spec("s3fs") is not None:
        pytest.skip("s3fs is installed here")
    done = subprocess.run(
        [*ADSMON, "analyze", "s3://bucket/flights/", "--report", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=WAIT_S,
    )
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "s3://" in done.stderr and "s3fs" in done.stderr
    assert "Traceback" not in done.stderr
