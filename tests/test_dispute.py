"""A dispute of every probe settled by the IMU's own prediction (the monitor's held readings)."""

from __future__ import annotations

import numpy as np
import pytest

from adsmon.core import monitor
from adsmon.core.engine import FdiEngine
from adsmon.core.reference import ReferenceEngine
from adsmon.evaluate import _engine, simulated_run, world_campaign


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("flights"))


@pytest.mark.parametrize(("aircraft", "seed"), [("c172p", 1), ("B747", 9)])
def test_two_pitots_drifting_slowly_together_are_isolated_not_the_healthy_third(cache, aircraft, seed):
    """Real JSBSim flights with every world mismatch (IMU biases and noise, each probe its own noise),
    calm air, two pitots drifting together at 0.05-0.3 m/s per second: the model followed the pair
    and the healthy third was isolated 2-5 s after the onset (both seeds did so before the rule)."""
    campaign = world_campaign(cache_dir=cache)
    run = simulated_run(campaign, aircraft, "world-drift-pair-slow", seed)
    faulty = {f["probe"] for f in run.manifest["faults"]}
    assert len(faulty) == 2
    isolated = {
        e.probe
        for e in _engine("adaptive-ekf", run, campaign.config).run(run.batch).events
        if e.kind == "isolated" and e.variable == "tas"
    }
    assert isolated == faulty


def held_state(moved, noise_sigma=0.1, q_gain=1.0, interval_s=0.04):
    """A monitor of three pitots in a dispute of all, each probe's held reading ``moved`` (m/s)
    from its reference; returns the arguments of ``_held_verdict``."""
    state = monitor.MonitorState(3, 50)
    mon = state.arrays
    n = 3
    mon[29][0, :n] = np.arange(n)
    mon[30][0] = n
    mon[37][0, monitor.HV_NOTED] = 1.0
    mon[36][:, monitor.H_REF] = 10.0
    mon[36][:, monitor.H_NOW] = 10.0 + np.asarray(moved)
    mon[8][:, 1] = interval_s
    pair_n = np.full((n, n), 1000, dtype=np.int64)
    pair_dis = np.zeros((n, n))
    pair_dis[0, 1] = pair_dis[0, 2] = 5.0  # probe 1 against the agreeing pair 2, 3
    window = np.full(n, 50, dtype=np.int64)
    return (
        0,
        mon[29][0],
        n,
        np.ones(n, dtype=np.bool_),
        np.zeros(n, dtype=np.bool_),
        pair_n,
        pair_dis,
        window,
        np.full(n, noise_sigma**2),
        np.array([q_gain, 1.0, 1.0]),
        mon,
    )


def test_the_probe_that_held_its_course_with_the_imu_settles_the_dispute():
    assert monitor._held_verdict(*held_state([0.02, 0.5, 0.45])) == 0b001  # the pair drifted
    assert monitor._held_verdict(*held_state([0.5, -0.02, 0.03])) == 0b110  # the lone probe did


def test_no_verdict_in_bumpy_air_nor_when_the_movements_say_nothing():
    # In turbulence a gust moves every probe off the IMU's prediction, and a fault can cancel it.
    assert monitor._held_verdict(*held_state([0.02, 0.5, 0.45], q_gain=1e3)) == 0
    # Every probe moved alike (a gust front): nobody stayed.
    assert monitor._held_verdict(*held_state([0.5, 0.48, 0.45])) == 0
    # One moved half-way: neither with those that stayed nor clearly off.
    assert monitor._held_verdict(*held_state([0.02, 0.5, 0.2])) == 0
    # Movements within the probes' noise (1 m/s per sample, smoothed over half a second).
    assert monitor._held_verdict(*held_state([0.02, 0.5, 0.45], noise_sigma=1.0)) == 0
    # No reference yet (no history before the dispute began).
    args = held_state([0.02, 0.5, 0.45])
    args[-1][36][:, monitor.H_REF] = np.nan
    assert monitor._held_verdict(*args) == 0


def test_the_kernel_and_the_reference_settle_the_dispute_alike(cache):
    """The c172p flight above: the numpy reference keeps the same held readings (every output and
    event equal to the compiled kernel's)."""
    campaign = world_campaign(cache_dir=cache)
    run = simulated_run(campaign, "c172p", "world-drift-pair-slow", 1)
    fast = FdiEngine(run.layout, campaign.config).run(run.batch)
    slow = ReferenceEngine(run.layout, campaign.config).run(run.batch)
    for name in ("state", "fused", "innovation", "mse", "threshold", "weight", "noise"):
        np.testing.assert_allclose(
            getattr(fast, name), getattr(slow, name), rtol=1e-9, atol=1e-12, err_msg=name
        )
    assert [(e.t, e.kind, e.variable, e.probe) for e in fast.events] == [
        (e.t, e.kind, e.variable, e.probe) for e in slow.events
    ]
    assert {e.probe for e in fast.events if e.kind == "isolated"} == {2, 3}
