"""Many logs: local processes or a Dask cluster, the fleet database, incremental re-runs.

:func:`run_fleet` analyses logs (paths, folders, fsspec URLs) one task per log, on local processes
by default or on a Dask distributed cluster (:mod:`adsmon.fleet.cluster`, the only module that
imports dask); :class:`~adsmon.fleet.db.FleetDatabase` keeps what was found (SQLite) so that a
re-run skips the logs already analysed with the same configuration.
"""

from __future__ import annotations

from .run import FleetRun, FleetSettings, run_campaign_on, run_fleet
from .tasks import LogJob, LogOutcome, analyze_job

__all__ = ["FleetRun", "FleetSettings", "LogJob", "LogOutcome", "analyze_job", "run_campaign_on", "run_fleet"]
