"""Shared fixtures: paths to the project's samples and to the shared real flight logs.

The real logs live in ``../shared/flightlogs`` beside the checkout (``ADSMON_SHARED_LOGS`` points
elsewhere). Without them, every test that reads one is skipped with that reason; in CI (``CI`` set)
they must be there and such a test fails instead.
"""

from __future__ import annotations

import inspect
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_LOGS = Path(os.environ.get("ADSMON_SHARED_LOGS") or ROOT.parent / "shared" / "flightlogs")
MISSING_SHARED_LOGS = (
    f"needs the real flight logs in {SHARED_LOGS} (../shared/flightlogs beside the checkout; "
    "see README, Quick start)"
)


def _absent() -> bool:
    return not SHARED_LOGS.is_dir()


def _under_shared(value) -> bool:
    return isinstance(value, Path) and (value == SHARED_LOGS or SHARED_LOGS in value.parents)


def _needs_shared_logs(item) -> bool:
    """The test takes the fixture, a parameter under SHARED_LOGS, or names such a module constant."""
    if "shared_logs" in getattr(item, "fixturenames", ()):
        return True
    callspec = getattr(item, "callspec", None)
    if callspec is not None and any(_under_shared(v) for v in callspec.params.values()):
        return True
    function = getattr(item, "function", None)
    if function is None:
        return False
    module = vars(inspect.getmodule(function) or object())
    return any(_under_shared(module.get(name)) for name in function.__code__.co_names)


def pytest_collection_modifyitems(config, items):
    if not _absent() or os.environ.get("CI"):
        return
    skip = pytest.mark.skip(reason=MISSING_SHARED_LOGS)
    for item in items:
        if _needs_shared_logs(item):
            item.add_marker(skip)


@pytest.fixture(scope="session")
def shared_logs() -> Path:
    """The real public flight logs of ../shared/flightlogs (never copied into the project)."""
    if _absent():
        if os.environ.get("CI"):
            pytest.fail(f"missing {SHARED_LOGS}: CI must have the shared flight logs beside the checkout")
        pytest.skip(MISSING_SHARED_LOGS)
    return SHARED_LOGS
