"""The streaming assembler (``adsmon run``) builds the same engine steps as the offline one."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
from pymavlink import mavutil

from adsmon.core.assemble import assemble
from adsmon.core.stream import StreamingAssembler
from adsmon.sources.adapter import MavlinkAdapter
from adsmon.sources.mavlink import READ_TYPES

from .conftest import ROOT, SHARED_LOGS
from .conftest import read_log_cached as read_log

LOGS = [
    ROOT / "logs" / "b747_table1-2.tlog",
    ROOT / "logs" / "b747_perpignan_pitch.tlog",
    SHARED_LOGS / "alfa_2018-07-30-17-36-35.tlog",
    SHARED_LOGS / "ardupilot_quadplane_sitl_vtol.tlog",
]


def streamed(path, plan):
    stream = StreamingAssembler(plan)
    adapter = MavlinkAdapter(stream, {})
    batches = []
    log = mavutil.mavlogfile(str(path), robust_parsing=True)
    with contextlib.redirect_stdout(io.StringIO()):
        while (msg := log.recv_match(type=set(READ_TYPES))) is not None:
            adapter.feed(msg)
            if stream.has_steps:
                batches.append(stream.take())
    log.close()
    stream.flush()
    if stream.has_steps:
        batches.append(stream.take())
    return batches


@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_streaming_steps_equal_offline_steps(path):
    offline = assemble(read_log(path))
    batches = streamed(path, offline.plan)
    want = offline.batch
    fields = [name for name in vars(want) if getattr(want, name) is not None]
    live = {name: np.concatenate([getattr(b, name) for b in batches]) for name in fields}
    assert all(getattr(b, name) is None for b in batches for name in vars(want) if name not in fields)
    for name in ("t", "imu", "attitude_fresh", "probes_fresh"):
        np.testing.assert_array_equal(live[name], getattr(want, name), err_msg=name)
    # Gravity: a position that arrives behind a newer one is put back in order offline but taken as
    # it comes live (twice in the quadplane log's first second: 2e-9 m/s^2).
    np.testing.assert_allclose(live["gravity"], want.gravity, rtol=1e-8)
    # Values are read only where fresh.
    fresh = want.probes_fresh
    np.testing.assert_allclose(live["probes"][fresh], want.probes[fresh], rtol=1e-12)
    # Ground velocity: the same, except at steps where a sample that came late was put back in
    # order offline (the quadplane log's first seconds); live takes it as it comes.
    differs = ~np.all((live["velocity"] == want.velocity) | np.isnan(want.velocity), axis=1)
    differs |= np.isnan(live["velocity"][:, 0]) != np.isnan(want.velocity[:, 0])
    assert differs.sum() <= offline.counts.get("reordered_velocity", 0)
    att = want.attitude_fresh
    np.testing.assert_allclose(live["attitude"][att], want.attitude[att], rtol=1e-12)
    np.testing.assert_allclose(live["heading"][att], want.heading[att], rtol=1e-12)
    if want.landed is not None:
        np.testing.assert_array_equal(live["landed"], want.landed)
