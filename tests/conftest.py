"""Shared fixtures: paths to the project's samples and to the shared real flight logs."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_LOGS = ROOT.parent / "shared" / "flightlogs"


@pytest.fixture(scope="session")
def shared_logs() -> Path:
    """The real public flight logs of ../shared/flightlogs (never copied into the project)."""
    if not SHARED_LOGS.is_dir():
        pytest.fail(f"missing {SHARED_LOGS}: the shared flight logs must sit beside the checkout")
    return SHARED_LOGS
