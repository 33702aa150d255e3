"""Fleet throughput: logs per minute on one process, on the local default (a process per worker)
and on a Dask cluster (``dask scheduler`` and ``dask worker`` processes on 127.0.0.1), the same
logs in the same run; the RSS of each cluster worker sampled over its run (flat: nothing kept per
log); the cluster's overhead per task; the time 50,000 such logs would take on N workers.

The logs: N symbolic links in a temporary folder, in turn to the simulated samples of ``logs/``
and the monitorable real logs of ``../shared/flightlogs`` (mixed formats and sizes). The cluster
is started and its workers warmed with a first pass (a cluster is long-lived); both are timed
apart. Prints one ``name value`` per line. Usage:
``python benches/bench_fleet.py [--logs 200] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from adsmon.fleet import FleetSettings, LogJob, analyze_job, run_fleet  # noqa: E402

SHARED = Path(os.environ.get("ADSMON_SHARED_LOGS") or ROOT.parent / "shared" / "flightlogs")
DASK = str(Path(sys.executable).with_name("dask"))
PROJECTED_LOGS = 50_000


def source_logs() -> list[Path]:
    """The samples and every real log adsmon can monitor (a log it refuses costs nothing to tell)."""
    candidates = sorted((ROOT / "logs").glob("*.tlog"))
    if SHARED.is_dir():
        candidates += sorted(p for p in SHARED.iterdir() if p.suffix in (".tlog", ".bin", ".ulg"))
    return [p for p in candidates if analyze_job(LogJob(str(p))).report is not None]  # also warms up


def flight_seconds(path: Path) -> float:
    time_ = analyze_job(LogJob(str(path))).report["time"]
    return time_.get("seconds", time_["last"] - time_["first"])


def timed(logs: list[str], settings: FleetSettings) -> float:
    start = time.perf_counter()
    run = run_fleet(logs, settings=settings)
    wall = time.perf_counter() - start
    bad = [o.error for o in run.outcomes if o.error]
    if bad:
        raise SystemExit(f"bench_fleet: {bad[0]}")
    return wall


def empty_tasks_s(folder: Path, settings: FleetSettings, n: int = 200) -> float:
    """Wall time per task of ``n`` tasks that do almost nothing (a missing log: one stat and a
    one-line error), through the same path as the logs: what the path itself costs per task."""
    missing = [str(folder / f"missing_{i}.tlog") for i in range(n)]
    start = time.perf_counter()
    run = run_fleet(missing, settings=settings)
    wall = time.perf_counter() - start
    assert all(o.failure == "bad_log" for o in run.outcomes)
    return wall / n


class RssSampler(threading.Thread):
    """Samples the RSS of every process under ``root`` (the dask worker's nanny: its workers)."""

    def __init__(self, root: int, every_s: float = 0.25) -> None:
        super().__init__(daemon=True)
        self.root, self.every_s = psutil.Process(root), every_s
        self.samples: dict[int, list[float]] = {}
        self.done = threading.Event()

    def run(self) -> None:
        while not self.done.is_set():
            for p in self.root.children(recursive=True):
                try:
                    if "spawn_main" in " ".join(p.cmdline()):  # a worker, not the resource tracker
                        self.samples.setdefault(p.pid, []).append(p.memory_info().rss / 1e6)
                except psutil.Error:
                    pass
            time.sleep(self.every_s)


def start_cluster(folder: Path, workers: int) -> tuple[list[subprocess.Popen], str]:
    scheduler_file = folder / "scheduler.json"
    log = open(folder / "dask.log", "wb")  # noqa: SIM115 - the processes hold it
    common = {"stdout": log, "stderr": log, "start_new_session": True}
    scheduler = subprocess.Popen(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", "127.0.0.1:0"]
        + ["--scheduler-file", str(scheduler_file)],
        **common,
    )
    # As the README deploys them: without Dask's profiler, whose history grows a worker's RSS.
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}
    worker = subprocess.Popen(
        [DASK, "worker", "--scheduler-file", str(scheduler_file), "--nworkers", str(workers)]
        + ["--nthreads", "1", "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"],
        env=env,
        **common,
    )
    from distributed import Client

    while not scheduler_file.exists():
        time.sleep(0.1)
    with Client(scheduler_file=str(scheduler_file), set_as_default=False) as client:
        client.wait_for_workers(workers, timeout=300)
        address = client.scheduler.address
    return [worker, scheduler], address


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    # Other work on the machine takes cores from both sides unequally: said beside the figures.
    print(f"load_average_at_start {os.getloadavg()[0]:.2f}")
    sources = source_logs()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        logs = []
        for i in range(args.logs):
            source = sources[i % len(sources)]
            link = folder / f"{i:05d}_{source.name}"
            link.symlink_to(source)
            logs.append(str(link))
        megabytes = sum(Path(p).stat().st_size for p in logs) / 1e6
        seconds = {p: flight_seconds(p) for p in sources}
        mean_s = statistics.mean(seconds[sources[i % len(sources)]] for i in range(len(logs)))
        print(f"logs {len(logs)} ({len(sources)} distinct, {megabytes:.0f} MB)")
        print(f"mean_flight_s {mean_s:.0f}")

        one = timed(logs, FleetSettings(workers=1))
        local = timed(logs, FleetSettings(workers=args.workers))
        local_empty = empty_tasks_s(folder, FleetSettings(workers=args.workers))

        start = time.perf_counter()
        processes, address = start_cluster(folder, args.workers)
        try:
            on_cluster = FleetSettings(scheduler=address)
            timed(logs[: 2 * args.workers], on_cluster)  # each worker imports adsmon once
            print(f"cluster_start_and_warm_s {time.perf_counter() - start:.1f}")
            sampler = RssSampler(processes[0].pid)
            sampler.start()
            cluster = timed(logs, on_cluster)
            sampler.done.set()
            sampler.join()
            cluster_empty = empty_tasks_s(folder, on_cluster)
        finally:
            for p in processes:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(60)

    print(f"load_average_at_end {os.getloadavg()[0]:.2f}")
    n = len(logs)
    per_log_s = one / n
    for name, wall in (("one_process", one), ("local_default", local), ("cluster", cluster)):
        print(f"logs_per_min_{name} {60 * n / wall:.1f}")
    print(f"ratio_local_default_to_one_process {one / local:.2f}")
    print(f"ratio_cluster_to_one_process {one / cluster:.2f}")
    print(f"seconds_per_log_one_process {per_log_s:.3f}")
    # What each path costs per task, measured apart on tasks that do nothing ...
    print(f"cluster_wall_per_empty_task_s {cluster_empty:.4f}")
    print(f"local_default_wall_per_empty_task_s {local_empty:.4f}")
    # ... and the workers' time beyond the work itself (one process's), which on a busy machine
    # also holds the cores other jobs took.
    overhead = (args.workers * cluster - one) / n
    print(f"cluster_worker_seconds_beyond_one_process_per_log {overhead:.3f}")
    print(f"local_default_worker_seconds_beyond_one_process_per_log {(args.workers * local - one) / n:.3f}")
    for pid, rss in sorted(sampler.samples.items()):
        tenth = max(1, len(rss) // 10)
        first, last = statistics.median(rss[:tenth]), statistics.median(rss[-tenth:])
        print(f"worker_rss_mb_first_tenth_last_tenth_max {first:.0f} {last:.0f} {max(rss):.0f} (pid {pid})")
    for workers in (2, 16, 64):
        hours = PROJECTED_LOGS * (per_log_s + cluster_empty * args.workers) / workers / 3600
        print(f"projected_hours_{PROJECTED_LOGS}_logs_on_{workers}_workers {hours:.1f}")


if __name__ == "__main__":
    main()
