"""The value given to the crew: in moving air, the fused probes weighed by their own noise."""

from __future__ import annotations

import numpy as np
import pytest

from adsmon.core import monitor
from adsmon.evaluate import _engine, given_value, simulated_run, world_campaign


@pytest.fixture(scope="module")
def cache(world_flights):
    return world_flights


def rms_against_median(run, out, settle_s):
    """The given value's RMS error over the probes' median's, per variable the run measures."""
    ratios = []
    for v in range(3):
        cols = np.flatnonzero(run.layout.variable_index == v)
        if not len(cols):
            continue
        fresh = run.batch.probes_fresh[:, cols]
        read = fresh.any(axis=1)
        median = np.full(len(read), np.nan)
        median[read] = np.nanmedian(np.where(fresh[read], run.batch.probes[read][:, cols], np.nan), axis=1)
        given = given_value(out, v, settle_s)
        keep = read & np.isfinite(given) & np.isfinite(run.truth[:, v])
        rms = [np.sqrt(np.mean((x[keep] - run.truth[keep, v]) ** 2)) for x in (given, median)]
        ratios.append(rms[0] / rms[1])
    return ratios


@pytest.mark.parametrize(
    ("aircraft", "scenario"),
    [("c172p", "world-turb-severe-none"), ("c172p:pitot", "world-turb-moderate-none")],
)
def test_in_turbulence_the_given_value_beats_the_median_of_the_probes(cache, aircraft, scenario):
    """Real JSBSim flights with every world mismatch, each probe its own noise (0.3x-5x the
    configured) and turbulence: the gusts move every probe alike, so eq. 30's MSE weights were
    nearly equal and the given value was as noisy as a plain mean (seed 2: 0.96-1.11 of the
    median's RMS on the five-state model, 1.04 on the wind model). Weighed by each probe's own
    noise it is 0.70-0.88."""
    campaign = world_campaign(cache_dir=cache)
    run = simulated_run(campaign, aircraft, scenario, 2)
    out = _engine("adaptive-ekf", run, campaign.config).run(run.batch)
    assert not [e for e in out.events if e.kind == "isolated"]
    ratios = rms_against_median(run, out, campaign.config.settle_s)
    assert max(ratios) < 0.9, ratios


def given_arguments(z, noise_var, mse, moving=True, interval_s=0.04, pair_count=10_000):
    """``_given_fusion``'s arguments for three probes of one variable (prediction 0, configured
    variance 1, each reading ``z``), and its result array (NaN where it writes nothing)."""
    n = len(z)
    mon = monitor.MonitorState(n, 50).arrays
    mon[8][:, 1] = interval_s  # each probe's usual interval
    mon[9][:] = noise_var
    mon[12][:, :] = pair_count
    mon[21][0] = 1e3 if moving else 1.0  # the process-noise gain: above CALM_Q_GAIN is moving air
    res = np.full((6, 3), np.nan)
    args = (
        0,
        np.arange(n, dtype=np.int64),
        n,
        np.asarray(z, dtype=float),
        0.0,
        np.ones(n, dtype=np.bool_),
        False,
        np.ones(n),
        np.asarray(mse, dtype=float),
        mon,
        res,
    )
    return args, res


def test_in_moving_air_each_probe_weighs_by_its_own_noise():
    args, res = given_arguments([1.0, 2.0, 4.0], [1.0, 1.0, 4.0], [5.0, 5.0, 8.0])
    monitor._given_fusion(*args)
    weights = np.array([1.0, 1.0, 0.25])  # (their estimates are taken as they are, less 0.4 %)
    assert res[5, 0] == pytest.approx(np.sum(weights * [1.0, 2.0, 4.0]) / weights.sum(), rel=1e-2)


def test_in_calm_air_the_model_keeps_its_fusion_unless_the_common_part_dominates():
    # The MSEs' common part (min MSE - noise = 0.5) below the loudest noise (4): left alone.
    args, res = given_arguments([1.0, 2.0, 4.0], [1.0, 1.0, 4.0], [1.5, 1.5, 4.5], moving=False)
    monitor._given_fusion(*args)
    assert np.isnan(res[5, 0])
    # A common part of 5 (the air, or the model's own error, moves every probe): noise weights.
    args, res = given_arguments([1.0, 2.0, 4.0], [1.0, 1.0, 4.0], [6.0, 6.0, 9.0], moving=False)
    monitor._given_fusion(*args)
    assert res[5, 0] == pytest.approx((1.0 + 2.0 + 0.25 * 4.0) / 2.25, rel=1e-2)


def test_a_reading_far_from_the_others_leaves_the_model_its_fusion():
    # Probe 3 reads 8 while the others read about 0: beyond 3 of its noise's standard deviations
    # from their noise-weighted value (a fault at its first sample, before its MSE rises).
    args, res = given_arguments([0.1, -0.1, 8.0], [0.5, 0.5, 0.5], [5.0, 5.0, 5.0])
    monitor._given_fusion(*args)
    assert np.isnan(res[5, 0])
    args, res = given_arguments([0.1, -0.1, 1.5], [0.5, 0.5, 0.5], [5.0, 5.0, 5.0])
    monitor._given_fusion(*args)
    assert res[5, 0] == pytest.approx(0.5)


def test_noise_estimates_that_differ_by_their_sampling_error_alone_weigh_the_same():
    # Three probes at 2.5 Hz: each noise estimate from about 300 samples has a 14 % standard
    # error, so estimates 0.9, 1.0 and 1.1 are no evidence: equal weights (the plain mean).
    z, noise, mse = [1.0, 2.0, 5.0], [0.9, 1.0, 1.1], [9.0, 9.0, 9.0]
    args, res = given_arguments(z, noise, mse, interval_s=0.4)
    monitor._given_fusion(*args)
    assert res[5, 0] == pytest.approx(8.0 / 3.0)
    # The same estimates from 25 Hz pairs (3000 samples, 4.5 %) keep 70 % of their spread.
    args, res = given_arguments(z, noise, mse, interval_s=0.04)
    monitor._given_fusion(*args)
    kept = 1.0 + 0.7 * (np.array(noise) - 1.0)
    assert res[5, 0] == pytest.approx(np.sum(np.array(z) / kept) / np.sum(1.0 / kept), rel=1e-9)
