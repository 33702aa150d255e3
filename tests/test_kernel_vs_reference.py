"""The compiled kernel and the readable numpy reference agree to 1e-9 (state, MSE, weights, events)."""

from __future__ import annotations

import numpy as np
import pytest

from adsmon.core import kernel
from adsmon.core.config import EngineConfig
from adsmon.core.engine import FdiEngine, PlainEkf
from adsmon.core.reference import ReferenceEngine, discretise
from adsmon.core.types import ProbeLayout
from adsmon.synthetic import SensorNoise, flight_batch, pitch_manoeuvre

LAYOUT = ProbeLayout((3, 3, 3))


def faulty_batch():
    noise = SensorNoise(air_every=2, attitude_every=4)
    batch, _ = flight_batch(pitch_manoeuvre(), 24.0, noise=noise, seed=4)
    t = batch.t
    a1, a2 = LAYOUT.column("alpha", 1), LAYOUT.column("alpha", 2)
    ramp = np.clip((t - 8.0) * 0.05, 0, 0.1) * (t < 16.0)
    batch.probes[:, a1] += ramp
    batch.probes[:, a2] += ramp
    batch.probes[(t > 12) & (t < 16), LAYOUT.column("tas", 3)] += 2.0
    batch.probes[1200, 0] = np.nan
    batch.probes_fresh[(t > 12) & (t < 15), LAYOUT.column("beta", 2)] = False  # a dropout
    return batch


def assert_same_run(fast, slow):
    """The kernel's and the reference's outputs agree to 1e-9, with the same isolations and events."""
    for name in ("state", "fused", "innovation", "mse", "threshold", "weight", "noise"):
        np.testing.assert_allclose(
            getattr(fast, name), getattr(slow, name), rtol=1e-9, atol=1e-12, err_msg=name
        )
    np.testing.assert_array_equal(fast.isolated, slow.isolated)
    assert [(e.t, e.kind, e.variable, e.probe) for e in fast.events] == [
        (e.t, e.kind, e.variable, e.probe) for e in slow.events
    ]


@pytest.mark.parametrize(
    ("plain", "gusts"), [(False, False), (True, False), (False, True)], ids=["adaptive", "plain", "gusts"]
)
def test_kernel_equals_reference(plain, gusts):
    batch = faulty_batch()
    cfg = EngineConfig(gust_sigma=(0.3, 0.002, 0.002)) if gusts else EngineConfig()
    fast = (PlainEkf if plain else FdiEngine)(LAYOUT, cfg).run(batch)
    slow = ReferenceEngine(LAYOUT, cfg, plain=plain).run(batch)
    assert_same_run(fast, slow)
    if not plain:
        assert {("alpha", 1), ("alpha", 2), ("tas", 3), ("beta", 2)} <= {
            (e.variable, e.probe) for e in fast.events
        }


@pytest.mark.parametrize("dt", [1e-3, 0.01, 0.2, 3.0])
def test_series_transition_matches_expm(dt):
    rng = np.random.default_rng(1)
    F = rng.normal(size=(5, 5))
    G = rng.normal(size=(5, 6))
    Phi, Psi = np.empty((5, 5)), np.empty((5, 5))
    kernel.transition(F, dt, Phi, Psi, np.empty((5, 5)), np.empty((5, 5)))
    Phi_ref, Gamma_ref = discretise(F, G, dt)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(Psi @ G, Gamma_ref, rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize(
    "scenario, seed", [("world-turb-light-table1-1", 1), ("world-turb-moderate-triple-pitot", 3)]
)
def test_kernel_equals_reference_with_the_lift_relations_in_use(tmp_path, scenario, seed):
    """Real JSBSim c172p flights in turbulence, an oscillating pair of vanes (alpha coasts on the
    IMU and the lift for a while), and every pitot running away (found by the lift's airspeed
    witness): the lift and side-force fits become ready, and the kernel and the reference still
    agree (their lift measurements, the witness, restarts and decisions included)."""
    from adsmon.core import lift
    from adsmon.evaluate import simulated_run, world_campaign

    campaign = world_campaign(cache_dir=str(tmp_path))
    run = simulated_run(campaign, "c172p", scenario, seed)
    engine = FdiEngine(run.layout, campaign.config)
    fast = engine.run(run.batch)
    fits = engine._state[7]
    assert fits[0][lift.L_SLOPE_KNOWN] == 1.0 and fits[1][lift.L_SLOPE_KNOWN] == 1.0
    slow = ReferenceEngine(run.layout, campaign.config).run(run.batch)
    assert_same_run(fast, slow)
    if "table1-1" in scenario:
        # Alpha coasted on the IMU and the lift (every vane out of the fusion, the model given).
        vanes = run.layout.variable_index == 1
        read = run.batch.probes_fresh[:, vanes].any(axis=1)
        out_of_fusion = np.nan_to_num(fast.weight[:, vanes]).sum(axis=1) == 0.0
        coasting = read & out_of_fusion & np.isfinite(fast.fused[:, 1]) & ~fast.median[:, 1]
        assert coasting.any()
    if "triple-pitot" in scenario:
        assert any(e.detail == "common_mode" for e in fast.events)


def test_kernel_equals_reference_where_the_imu_settles_a_dispute_of_every_pitot(tmp_path):
    """A real JSBSim c172p flight with every world mismatch, two pitots drifting slowly together:
    the reference keeps the same held readings as the kernel, and the healthy pitot was fused
    alone while the drifting pair was still in (the IMU's verdict, see the monitor's
    HELD_BUCKETS)."""
    from adsmon.evaluate import simulated_run, world_campaign

    campaign = world_campaign(cache_dir=str(tmp_path))
    run = simulated_run(campaign, "c172p", "world-drift-pair-slow", 1)
    fast = FdiEngine(run.layout, campaign.config).run(run.batch)
    slow = ReferenceEngine(run.layout, campaign.config).run(run.batch)
    assert_same_run(fast, slow)
    faulty = sorted(run.layout.column("tas", f["probe"]) for f in run.manifest["faults"])
    (healthy,) = set(range(3)) - set(faulty)
    pair_in = ~fast.isolated[:, faulty].any(axis=1)
    assert (pair_in & (fast.weight[:, healthy] == 1.0)).any()
