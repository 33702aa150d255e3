"""Shared fixtures: paths to the project's samples and to the shared real flight logs.

The real logs live in ``../shared/flightlogs`` beside the checkout (``ADSMON_SHARED_LOGS`` points
elsewhere). Without them, every test that reads one is skipped with that reason; in CI (``CI`` set)
they must be there and such a test fails instead.
"""

from __future__ import annotations

import os

# Small matrices, many times (the reference engine's expm, the filters' numpy): OpenBLAS's thread
# pool only costs there, and on a busy machine its spinning threads make each call up to ten times
# slower. Set before numpy is first imported (this file is); subprocesses inherit it; a value the
# caller set wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import copy  # noqa: E402
import hashlib  # noqa: E402
import inspect  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

import adsmon.sources  # noqa: E402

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
def world_flights(tmp_path_factory) -> str:
    """One JSBSim flight cache for the modules that fly world seeds: a flight is simulated once a
    session (keyed by its spec), whichever module asks first; each xdist worker has its own."""
    return str(tmp_path_factory.mktemp("world-flights"))


@pytest.fixture(scope="session")
def shared_logs() -> Path:
    """The real public flight logs of ../shared/flightlogs (never copied into the project)."""
    if _absent():
        if os.environ.get("CI"):
            pytest.fail(f"missing {SHARED_LOGS}: CI must have the shared flight logs beside the checkout")
        pytest.skip(MISSING_SHARED_LOGS)
    return SHARED_LOGS


# -- one parse per log and session ------------------------------------------------------------------
# Parsing a log with pymavlink takes seconds, and many tests analyse the same few logs (the samples,
# the ALFA flights). The first read of a file's bytes is the product's own; later reads of the same
# bytes at the same path get a deep copy of that Recording. A read with a progress callback, and a
# read that raises, are never cached; the reader's own tests import ``read_log`` directly and always
# parse. A cached read hands out no parts (``on_part``: a reader may never call it); the tests of
# filtering while reading restore the real reader.
_READ_LOG = adsmon.sources.read_log
_RECORDINGS: dict = {}


def read_log_cached(path, progress=None, on_part=None):
    """``adsmon.sources.read_log``, parsed once per (path, content) in a session (per xdist worker)."""
    if progress is not None:
        return _READ_LOG(path, progress)
    try:
        key = (os.fspath(path), hashlib.sha1(Path(path).read_bytes()).hexdigest())
    except OSError:
        return _READ_LOG(path)  # let the reader say what is wrong
    if key not in _RECORDINGS:
        _RECORDINGS[key] = _READ_LOG(path)
    return copy.deepcopy(_RECORDINGS[key])


@pytest.fixture(scope="session", autouse=True)
def _one_parse_per_log():
    import adsmon.service  # here, not at collection: a run that only skips need not import it

    mp = pytest.MonkeyPatch()
    mp.setattr(adsmon.sources, "read_log", read_log_cached)
    mp.setattr(adsmon.service, "read_log", read_log_cached)
    yield
    mp.undo()
