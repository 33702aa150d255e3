"""A fleet run: many logs, on local processes (the default) or a Dask cluster, into a report folder
and the fleet database.

The default is a pool of local processes (:mod:`concurrent.futures`), not a Dask cluster on this
machine: it starts sooner and costs less per log. A cluster (``scheduler``) is used when the work
goes to other machines, or to get a per-task timeout and retries after worker crashes
(``scheduler="local"`` starts one here). Only this process writes: the report folder and the
database; the workers return their reports.
"""

from __future__ import annotations

import concurrent.futures
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..core.assemble import AssemblyOptions
from ..core.config import EngineConfig
from ..service import Injection
from .tasks import LogJob, LogOutcome, analyze_job, file_digest, file_stamp, find_sources, write_report

if TYPE_CHECKING:
    from ..evaluate import Campaign, Row


@dataclass(frozen=True)
class FleetSettings:
    """Where a fleet's tasks run.

    ``scheduler``: None for local processes (``workers`` of them, default one per core); ``"local"``
    for a Dask cluster of ``workers`` local processes that adsmon starts on ``bind``; else the
    address of a running Dask scheduler. ``task_timeout_s``: a log whose task runs longer is
    reported and the rest goes on (needs a Dask cluster: given alone, one is started here).
    ``connect_timeout_s``: how long a scheduler has to answer.
    """

    scheduler: str | None = None
    task_timeout_s: float | None = None
    workers: int | None = None
    bind: str = "127.0.0.1"
    connect_timeout_s: float = 30.0


@dataclass
class FleetRun:
    """What a fleet run did: an outcome per log analysed (in the order of the logs) and the logs
    skipped because the database already held them with the same file and configuration."""

    outcomes: list[LogOutcome] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


def run_fleet(
    sources: list[str | Path],
    config: EngineConfig | None = None,
    options: AssemblyOptions | None = None,
    injection: Injection | None = None,
    settings: FleetSettings | None = None,
    report_dir: str | Path | None = None,
    db_path: str | Path | None = None,
    on_outcome: Callable[[LogOutcome], None] | None = None,
) -> FleetRun:
    """Analyse many logs (paths, folders, fsspec URLs); one bad, hung or crashing log is reported
    and the rest go on. ``on_outcome`` is told of each log as it finishes.

    Raises
    ------
    adsmon.sources.SourceError
        A folder holds no log or a URL cannot be used (before any work).
    adsmon.fleet.db.FleetDatabaseError, adsmon.fleet.cluster.ClusterError
        The database or the cluster cannot be used (one line).
    """
    settings = settings or FleetSettings()
    found = find_sources([str(s) for s in sources])
    run = FleetRun()
    db = None
    if db_path is not None:
        from .db import FleetDatabase, configuration_digest

        db = FleetDatabase(db_path)
        config_digest = configuration_digest(config, options, injection)
    try:
        todo: list[tuple[str, str | None, float | None]] = []
        for source in found:
            digest, modified = None, None
            if db is not None:
                size, modified = file_stamp(source)
                digest = db.known_digest(source, size, modified)
                if digest is None:
                    digest = file_digest(source)
                    db.remember_digest(source, size, modified, digest)
                if db.analysed(digest, config_digest):
                    run.skipped.append(source)
                    continue
            todo.append((source, digest, modified))
        jobs = [LogJob(source, config, options, injection) for source, _, _ in todo]
        by_index: dict[int, LogOutcome] = {}
        for index, outcome in _execute(jobs, settings):
            if outcome.report is not None and report_dir is not None:
                write_report(outcome.report, report_dir)
            if db is not None:
                _, digest, modified = todo[index]
                db.record(outcome, digest, config_digest, modified)
            by_index[index] = outcome
            if on_outcome is not None:
                on_outcome(outcome)
        run.outcomes = [by_index[i] for i in range(len(jobs))]
    finally:
        if db is not None:
            db.close()
    return run


def _execute(jobs: list[LogJob], settings: FleetSettings) -> Iterator[tuple[int, LogOutcome]]:
    if settings.scheduler is not None or settings.task_timeout_s is not None:
        from .cluster import LOCAL_CLUSTER, cluster_client, run_logs

        with cluster_client(
            settings.scheduler or LOCAL_CLUSTER, settings.workers, settings.bind, settings.connect_timeout_s
        ) as client:
            yield from run_logs(client, jobs, settings.task_timeout_s)
        return
    workers = settings.workers or min(len(jobs), os.cpu_count() or 1)
    if workers <= 1 or len(jobs) <= 1:
        yield from ((i, analyze_job(job)) for i, job in enumerate(jobs))
        return
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(analyze_job, job) for job in jobs]
        for i, (future, job) in enumerate(zip(futures, jobs)):
            try:
                yield i, future.result()
            except concurrent.futures.process.BrokenProcessPool:
                # A worker process died (a crash, out of memory): the pool is lost with it.
                yield (
                    i,
                    LogOutcome(
                        job.source,
                        error=f"{job.source}: not analysed: a worker process died (a crash or out of memory; "
                        "--scheduler local retries such logs on another worker)",
                        failure="crash",
                    ),
                )


def run_campaign_on(
    campaign: Campaign,
    settings: FleetSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[Row]:
    """:func:`adsmon.evaluate.run_campaign` on the campaign's local processes, or with one task per
    campaign chunk (a flight and scenario, every seed) on a Dask cluster (``settings.scheduler``).

    Raises
    ------
    adsmon.fleet.cluster.ClusterError
        The cluster cannot be used, or a chunk crashed every worker it was tried on (one line).
    """
    from ..evaluate import run_campaign

    settings = settings or FleetSettings()
    if settings.scheduler is None:
        return run_campaign(campaign, progress)
    from .cluster import cluster_client, task_mapper

    with cluster_client(
        settings.scheduler, settings.workers, settings.bind, settings.connect_timeout_s
    ) as client:
        return run_campaign(campaign, progress, task_mapper(client))
