"""Tasks on a Dask distributed cluster: one log, or one campaign chunk, per task.

This module alone imports dask. What it adds to what Dask does by itself:

- a per-task timeout: Dask has none. The workers say which of adsmon's tasks they are executing
  and for how long (:func:`running_tasks`, asked once a second); a task over the limit is
  cancelled and its worker restarted by its nanny (a hung read cannot be interrupted otherwise),
  and the log is reported as timed out;
- a worker that dies (a crash, out of memory, killed) is Dask's to handle: the tasks it held run
  again elsewhere, and a task on which ``distributed.scheduler.allowed-failures`` + 1 workers died
  (3 + 1 by default) is given up: the log is reported as crashing its worker;
- a cluster that adsmon starts itself (``--scheduler local``) binds its scheduler, workers and
  dashboard to 127.0.0.1 unless told otherwise, and its workers run without Dask's statistical
  profiler (:data:`WORKER_CONFIG`);
- a finished task's result is let go as soon as the client has it (a worker keeps the result of
  every task whose future is held: a run of many logs would keep them all).
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import socket
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import dask
import distributed

from .tasks import ClusterError, LogJob, LogOutcome, analyze_job

#: The workers of a cluster adsmon starts: Dask's statistical profiler off. It keeps the last
#: 1000 one-second profiles of each worker's thread (distributed.admin.low-level-log-length), of
#: adsmon's deep call trees: a worker's RSS rose by 40 MB over 1200 logs with it, and still rose;
#: without it, flat after the first 300 (benches/RESULTS.md).
WORKER_CONFIG = {"distributed.worker.profile.enabled": False}
#: ``--scheduler local``: adsmon starts a cluster of local processes for the run.
LOCAL_CLUSTER = "local"
#: How long a refused connection to a scheduler is tried again (one starting up), s.
REFUSED_RETRY_S = 5.0
#: How often the client looks for finished and over-long tasks.
POLL_S = 1.0
#: One task per worker thread at a time: a task queued behind one that kills its worker would
#: be counted as a suspect of that death too (Dask's default sends 1.1 x threads, rounded up).
SATURATION = 1.0

# In a worker process: adsmon's tasks executing there, key -> time.monotonic() at their start.
_STARTED: dict[str, float] = {}


def running_tasks() -> dict[str, float]:
    """In a worker: adsmon's tasks executing there and for how many seconds (``Client.run``)."""
    now = time.monotonic()
    return {key: now - start for key, start in list(_STARTED.items())}


def _timed(function: Callable, *args):
    """Run ``function(*args)`` as a task whose start the worker records for the timeout."""
    key = str(distributed.get_worker().get_current_task())
    _STARTED[key] = time.monotonic()
    try:
        return function(*args)
    finally:
        _STARTED.pop(key, None)


@contextlib.contextmanager
def cluster_client(
    scheduler: str, workers: int | None = None, bind: str = "127.0.0.1", connect_timeout_s: float = 30.0
) -> Iterator[distributed.Client]:
    """A client of the scheduler at ``scheduler`` (``tcp://HOST:PORT``, ``HOST:PORT``), or of a
    cluster of ``workers`` local processes that adsmon starts (``scheduler == "local"``; scheduler,
    workers and dashboard on ``bind``; the dashboard's address is logged at INFO).

    Raises
    ------
    ClusterError
        The scheduler does not answer or the address is not one (one line).
    """
    with contextlib.ExitStack() as stack:
        if scheduler == LOCAL_CLUSTER:
            stack.enter_context(
                dask.config.set({"distributed.scheduler.worker-saturation": SATURATION, **WORKER_CONFIG})
            )
            try:
                cluster = stack.enter_context(
                    distributed.LocalCluster(
                        n_workers=workers or os.cpu_count() or 1,
                        threads_per_worker=1,
                        processes=True,
                        host=bind,
                        scheduler_port=0,
                        dashboard_address=f"{bind}:0",
                        silence_logs=logging.ERROR,
                    )
                )
            except OSError as exc:
                raise ClusterError(f"--scheduler local: cannot start a cluster on {bind} ({exc})") from None
            logging.getLogger(__name__).info("dashboard: %s", cluster.dashboard_link)
            address = cluster.scheduler_address
        else:
            address = scheduler
            _check_reachable(scheduler, connect_timeout_s)
        try:
            client = distributed.Client(address, timeout=connect_timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ClusterError(
                f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({reason})"
            ) from None
        stack.enter_context(client)
        yield client


def _check_reachable(scheduler: str, timeout_s: float) -> None:
    """Refuse an address that is not one, or a TCP address nothing answers on, before a Client is
    made (one that fails to connect lingers and complains at exit)."""
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        protocol, location = parse_address(scheduler)
        host, port = parse_host_port(location)
    except ValueError as exc:
        raise ClusterError(f"--scheduler {scheduler}: not a scheduler address ({exc})") from None
    if protocol not in ("tcp", "tls"):
        return  # another transport: the Client says
    deadline = time.monotonic() + min(timeout_s, REFUSED_RETRY_S)
    while True:
        try:
            socket.create_connection((host, port), timeout=timeout_s).close()
            return
        except OSError as exc:
            # A scheduler starting up may refuse for a moment; an unknown host stays unknown.
            if not isinstance(exc, ConnectionRefusedError) or time.monotonic() >= deadline:
                reason = exc.strerror or str(exc) or type(exc).__name__
                raise ClusterError(
                    f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({reason})"
                ) from None
            time.sleep(0.2)


def run_logs(
    client: distributed.Client, jobs: list[LogJob], task_timeout_s: float | None = None
) -> Iterator[tuple[int, LogOutcome]]:
    """Analyse each log in a task of its own; ``(index in jobs, outcome)`` as each one finishes.

    A log whose task runs longer than ``task_timeout_s`` is a ``timeout`` outcome (its worker is
    restarted); one on which too many workers died is a ``crash`` outcome. Any other exception in
    a task is a bug: it propagates.
    """
    run = uuid.uuid4().hex[:8]
    futures = {
        client.submit(
            _timed, analyze_job, job, key=f"adsmon-log-{i}-{Path(job.source).name}-{run}", pure=False
        ): i
        for i, job in enumerate(jobs)
    }
    by_key = {f.key: f for f in futures}
    pending = set(futures)
    finished: queue.SimpleQueue = queue.SimpleQueue()
    for future in futures:
        future.add_done_callback(finished.put)

    def forget(future: distributed.Future) -> int:
        # A result stays in its worker's memory while a future of it is held: each one is let
        # go as soon as it is taken, so that a worker holds no log's report after its task.
        pending.discard(future)
        by_key.pop(future.key, None)
        i = futures.pop(future)
        future.release()
        return i

    next_check = time.monotonic() + POLL_S
    while pending:
        with contextlib.suppress(queue.Empty):
            future = finished.get(timeout=POLL_S)
            while True:
                if future in pending:  # not one given up on a timeout (its cancel ends it too)
                    outcome = _outcome(future, jobs[futures[future]])
                    yield forget(future), outcome
                future = finished.get_nowait()
        if task_timeout_s is None or not pending or time.monotonic() < next_check:
            continue
        next_check = time.monotonic() + POLL_S  # a broadcast to every worker: once a second at most
        for worker, tasks in _executing(client).items():
            over = [by_key[k] for k, s in tasks.items() if s > task_timeout_s and by_key.get(k) in pending]
            for future in over:
                client.cancel(future, force=True)
                i = forget(future)
                source = jobs[i].source
                error = f"{source}: not analysed: its task ran over {task_timeout_s:g} s (the task timeout)"
                yield i, LogOutcome(source, error=error, failure="timeout")
            if over:
                # The stuck thread cannot be stopped from outside: its worker's nanny restarts it.
                with contextlib.suppress(Exception):
                    client.restart_workers([worker], raise_for_error=False)


def _executing(client: distributed.Client) -> dict[str, dict[str, float]]:
    """adsmon's tasks executing on each worker and for how long (workers that cannot say: none)."""
    try:
        answers = client.run(running_tasks, on_error="return")
    except (OSError, TimeoutError):
        return {}
    return {w: a for w, a in answers.items() if isinstance(a, dict)}


def _outcome(future: distributed.Future, job: LogJob) -> LogOutcome:
    try:
        return future.result()
    except distributed.KilledWorker as exc:
        return LogOutcome(
            job.source,
            error=f"{job.source}: not analysed: {exc.allowed_failures + 1} workers died running it "
            "(a crash or out of memory)",
            failure="crash",
        )
    except distributed.client.FutureCancelledError:
        return LogOutcome(
            job.source, error=f"{job.source}: not analysed: its task was cancelled", failure="crash"
        )


def task_mapper(client: distributed.Client) -> Callable[..., Iterator]:
    """``map_tasks(function, *iterables)``: the results of one task per item, in order (what
    :func:`adsmon.evaluate.run_campaign` takes to run its chunks on the cluster).

    Raises
    ------
    ClusterError
        A task on which too many workers died (one line).
    """

    def map_tasks(function: Callable, *iterables: Iterable) -> Iterator:
        futures = client.map(function, *iterables, pure=False)
        for future in futures:
            try:
                yield future.result()
            except distributed.KilledWorker as exc:
                client.cancel(futures)
                raise ClusterError(
                    f"a campaign task was given up: {exc.allowed_failures + 1} workers died running it "
                    "(a crash or out of memory)"
                ) from None

    return map_tasks
