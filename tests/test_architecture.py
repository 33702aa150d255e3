"""Each outside library is owned by the few modules whose job it is; the core stays pure."""

from __future__ import annotations

import ast

from .conftest import ROOT

OWNERS = {
    "click": ("adsmon/cli.py", "fault_injector/cli.py"),
    "rerun": ("adsmon/sinks/rerun.py",),
    "pyarrow": ("adsmon/sinks/rerun.py",),  # Rerun's own columns
    "pymavlink": (
        "adsmon/sources/",
        "adsmon/sinks/mavlink.py",
        "fault_injector/tlog.py",
        "fault_injector/proxy.py",
    ),
    "pyulog": ("adsmon/sources/",),
    "jsbsim": ("fault_injector/simulate.py",),
    # Many logs: the Dask cluster, the files it reads by URL, the fleet database.
    "dask": ("adsmon/fleet/cluster.py",),
    "distributed": ("adsmon/fleet/cluster.py",),
    "fsspec": ("adsmon/fleet/",),
    "sqlite3": ("adsmon/fleet/db.py",),
}
# I/O of any kind the pure core must not do.
CORE_FORBIDDEN = {
    "socket",
    "subprocess",
    "threading",
    "time",
    "signal",
    "os",
    "io",
    "sys",
    "pathlib",
    "logging",
}


def imports(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


def python_files():
    for package in ("adsmon", "fault_injector"):
        yield from (ROOT / package).rglob("*.py")


def test_outside_libraries_only_in_their_owners():
    wrong = []
    for path in python_files():
        rel = path.relative_to(ROOT).as_posix()
        for name in imports(path):
            owners = OWNERS.get(name)
            if owners and not rel.startswith(owners):
                wrong.append(f"{rel} imports {name}")
    assert not wrong, wrong


def test_core_does_no_io_and_prints_nothing():
    for path in (ROOT / "adsmon" / "core").rglob("*.py"):
        used = set(imports(path))
        assert not used & CORE_FORBIDDEN, (path.name, used & CORE_FORBIDDEN)
        assert not used & set(OWNERS), path.name
        assert "print(" not in path.read_text() and "open(" not in path.read_text(), path.name
