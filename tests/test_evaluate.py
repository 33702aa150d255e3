"""adsmon evaluate: numbers from real simulated runs (and a real log), scored with DESIGN's rules."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from adsmon.cli import main as cli
from adsmon.core.baselines import MedianVoter, VoterConfig
from adsmon.core.config import EngineConfig
from adsmon.evaluate import (
    DEFAULT_SCENARIOS,
    SCENARIOS,
    VARIANTS_PER_AIRCRAFT,
    WORLD_SCENARIOS,
    Campaign,
    flight_spec,
    run_campaign,
    simulated_run,
    simulated_streams,
    streams_batch,
    tlog_batch,
    voter_threshold_needed,
    world_campaign,
    world_draw,
)

from .conftest import SHARED_LOGS

ALFA = SHARED_LOGS / "alfa_2018-07-30-17-36-35.tlog"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("flights"))


@pytest.fixture(scope="module")
def quick_rows(cache):
    result = CliRunner().invoke(cli, ["evaluate", "--quick", "--json", "--cache-dir", cache])
    assert result.exit_code == 0, result.output
    return {(r["method"], r["scenario"]): r for r in json.loads(result.output)}


def test_quick_campaign_adaptive_ekf_isolates_the_pairs_and_the_voter_fails_double_faults(quick_rows):
    rows = quick_rows
    for scenario in ("table1-1", "table1-2", "table1-3", "table1-4"):
        ekf = rows[("adaptive-ekf", scenario)]
        assert ekf["detected"] == ekf["faults"] > 0 and ekf["correct"] == ekf["variables"]
        assert ekf["false_alarms"] == 0
        assert ekf["dtp_p95"] < 1.0  # within t_max
        voter = rows[("median-voter", scenario)]
        assert voter["detected"] == 0  # two probes failing alike win the vote
        plain = rows[("plain-ekf", scenario)]
        assert plain["detected"] == 0  # no isolation at all
    assert rows[("median-voter", "table1-2")]["false_alarms"] > 0  # it votes out the healthy probe
    assert all(r["false_alarms"] == 0 for (m, s), r in rows.items() if s == "clean-pitch")
    # After isolation the adaptive EKF's airspeed stays near the truth; the others follow the pair (the
    # plain EKF's estimate filters the pair's noise, but not its error).
    adaptive_rms = rows[("adaptive-ekf", "table1-3")]["rms_tas_m_s"]
    assert adaptive_rms < 0.3
    assert rows[("plain-ekf", "table1-3")]["rms_tas_m_s"] > 2.0 * adaptive_rms
    assert rows[("median-voter", "table1-3")]["rms_tas_m_s"] > 1.0


def test_markdown_summary_then_rows(cache):
    result = CliRunner().invoke(
        cli, ["evaluate", "--quick", "--cache-dir", cache, "--method", "adaptive-ekf"]
    )
    assert result.exit_code == 0, result.output
    summary, table = result.output.split("\n\n", 1)
    assert summary.startswith("| method | flights | faults detected |")
    assert table.startswith("| method | flight | scenario |")
    assert "| adaptive-ekf | B747 | perpignan | 2 |" in table
    assert "median-voter" not in table


def test_faulty_probes_and_onsets_are_drawn_per_seed_and_reproducible(cache):
    campaign = Campaign(cache_dir=cache, aircraft=("B747",))
    draws = []
    for seed in range(1, 9):
        faults = simulated_run(campaign, "B747", "table1-1", seed).manifest["faults"]
        draws.append((tuple(f["probe"] for f in faults), faults[0]["t_start"]))
    assert len({probes for probes, _ in draws}) > 1
    assert len({onset for _, onset in draws}) == len(draws)
    again = simulated_run(campaign, "B747", "table1-1", 3)
    assert again.manifest["faults"][0]["t_start"] == draws[2][1]
    first = simulated_run(campaign, "B747", "bias-1pct", 5).manifest["faults"]
    assert first == simulated_run(campaign, "B747", "bias-1pct", 5).manifest["faults"]


def test_flights_are_cached_by_their_parameters(cache):
    from fault_injector.simulate import simulate, simulate_cached

    spec = flight_spec(Campaign(), "c172p", SCENARIOS["clean-roll-doublet"])
    flown = simulate_cached(spec, cache)
    assert len(list(Path(cache).glob("c172p-roll-doublet-*.npz"))) == 1
    read = simulate_cached(spec, cache)
    np.testing.assert_array_equal(read.state, flown.state)
    np.testing.assert_array_equal(read.imu, simulate(spec).imu)  # JSBSim is deterministic
    assert read.gravity == flown.gravity


def test_dropout_bias_drift_and_a_settled_wind_on_both_aircraft(cache):
    campaign = Campaign(
        scenarios=("dropout", "bias-3pct", "drift", "clean-wind"),
        seeds=(1, 2),
        methods=("adaptive-ekf", "median-voter"),
        cache_dir=cache,
    )
    rows = {(r.method, r.flight, r.scenario): r for r in run_campaign(campaign)}
    for aircraft in ("B747", "c172p"):
        for scenario in ("dropout", "bias-3pct", "drift"):
            r = rows[("adaptive-ekf", aircraft, scenario)]
            assert r.detected == r.faults == 2 and r.false_alarms == 0, (aircraft, scenario)
        assert rows[("median-voter", aircraft, "dropout")].detected == 2  # silence is plain to see
        wind = rows[("adaptive-ekf", aircraft, "clean-wind")]
        assert wind.false_alarms == 0 and wind.flights == 2


def test_real_log_rows_triplex_emulated(cache):
    campaign = Campaign(
        scenarios=("table1-1", "table1-3", "none"),
        seeds=(1,),
        aircraft=(),
        real_logs=(str(ALFA),),
        workers=1,
        cache_dir=cache,
    )
    rows = {(r.method, r.scenario): r for r in run_campaign(campaign)}
    assert ("adaptive-ekf", "table1-1") not in rows  # the log has no vanes: no alpha to corrupt
    noisy = rows[("adaptive-ekf", "table1-3")]
    assert noisy.flight == f"real:{ALFA.name}" and noisy.faults == 2
    assert noisy.flight_hours == pytest.approx(132.7 / 3600, rel=0.02)
    assert rows[("plain-ekf", "none")].false_alarms == 0


def test_save_writes_an_rrd_with_the_tables_and_a_labelled_grid_per_metric(cache, tmp_path):
    out = tmp_path / "campaign.rrd"
    result = CliRunner().invoke(
        cli, ["evaluate", "--quick", "--cache-dir", cache, "--save", str(out), "--scenario", "table1-2"]
    )
    assert result.exit_code == 0, result.output
    rerun = Path(sys.executable).with_name("rerun")
    printed = subprocess.run([str(rerun), "rrd", "print", "-v", str(out)], capture_output=True, text=True)
    assert printed.returncode == 0, printed.stderr
    for path in (
        "/campaign/summary",
        "/campaign/table",
        "/campaign/missed_detection_rate",
        "/campaign/false_alarms_per_hour",
    ):
        assert path in printed.stdout, path
    assert "/campaign/rows" not in printed.stdout  # no lookup table of numbered bars


def test_unknown_scenario_is_one_line():
    result = CliRunner().invoke(cli, ["evaluate", "--quick", "--scenario", "nope"])
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        f"adsmon: --scenario nope: unknown (known: {', '.join(SCENARIOS)})"
    ]


def test_pitot_only_flights_run_the_wind_model(cache):
    campaign = Campaign(
        scenarios=("table1-1", "bias-3pct", "clean-turbulence-moderate"),
        aircraft=("c172p:pitot",),
        seeds=(1, 2),
        methods=("adaptive-ekf",),
        cache_dir=cache,
    )
    run = simulated_run(campaign, "c172p:pitot", "bias-3pct", 1)
    assert run.layout.counts == (3, 0, 0) and run.batch.velocity is not None
    rows = {r.scenario: r for r in run_campaign(campaign)}
    assert "table1-1" not in rows  # an alpha fault: no vanes on this flight
    assert rows["bias-3pct"].detected == rows["bias-3pct"].faults == 2
    assert rows["clean-turbulence-moderate"].false_alarms == 0  # gusts pass for wind


@pytest.mark.parametrize(("aircraft", "scenario"), [("B747", "world-none"), ("c172p:pitot", "world-gps-lag")])
def test_the_production_path_gives_the_same_engine_steps_as_the_direct_one(cache, aircraft, scenario):
    """The same flight and seed through a .tlog, read_log and assemble: the same steps, within the
    log's quantisation (float32 fields, cm/s GPS velocity), so the two paths cannot drift apart."""
    campaign = world_campaign(cache_dir=cache)
    streams, truth, manifest, gravity = simulated_streams(campaign, aircraft, scenario, 25)
    direct, layout = streams_batch(streams, gravity, aircraft.endswith(":pitot"))
    assembly = tlog_batch(streams)
    produced = assembly.batch
    assert assembly.layout.counts == layout.counts
    np.testing.assert_allclose(produced.t, direct.t, atol=1e-6)
    np.testing.assert_allclose(produced.imu, direct.imu, atol=1e-5)
    np.testing.assert_array_equal(produced.probes_fresh, direct.probes_fresh)
    fresh = direct.probes_fresh
    np.testing.assert_allclose(produced.probes[fresh], direct.probes[fresh], rtol=1e-6, atol=1e-7)
    at = direct.attitude_fresh & produced.attitude_fresh
    np.testing.assert_allclose(produced.attitude[at], direct.attitude[at], atol=1e-6)
    np.testing.assert_allclose(produced.gravity, direct.gravity, atol=1e-3)
    if direct.velocity is not None:
        np.testing.assert_allclose(produced.velocity, direct.velocity, atol=0.006)
    # The campaign takes that path for seeds that are multiples of tlog_every.
    run = simulated_run(campaign, aircraft, scenario, 25)
    assert run.manifest["path"] == "tlog" and len(run.truth) == len(produced)
    assert "path" not in simulated_run(campaign, aircraft, scenario, 24).manifest


def test_world_rows_draw_their_world_per_seed_and_never_tell_the_engine(cache):
    campaign = world_campaign(cache_dir=cache)
    assert campaign.config == EngineConfig() and not set(WORLD_SCENARIOS) & set(DEFAULT_SCENARIOS)
    assert Campaign().scenarios == DEFAULT_SCENARIOS
    world = SCENARIOS["world-none"]
    specs = {flight_spec(campaign, "B747", world, seed) for seed in range(1, 51)}
    assert len(specs) == VARIANTS_PER_AIRCRAFT  # bounded: the cache holds 12 trajectories
    assert {s.manoeuvre for s in specs} == {"cruise", "pitch", "roll-doublet", "turn", "climb"}
    assert all(s.earth == "wgs84" and s.settle_s == 30.0 for s in specs)
    turbulent = {flight_spec(campaign, "B747", SCENARIOS["world-turb-light-none"], s) for s in range(1, 51)}
    assert len(turbulent) == 50  # a distinct turbulence realisation per seed
    sensors, triplex, drawn = world_draw("B747", world, 7)
    assert 0.05 <= np.abs(sensors.accel_bias_m_s2).min() and np.abs(sensors.accel_bias_m_s2).max() <= 0.3
    assert 3 * 0.01 <= sensors.accel_sigma_m_s2 <= 30 * 0.01
    noise_x = np.array(triplex.probe_sigma["tas"]) / 0.1
    assert noise_x.min() >= 0.3 and noise_x.max() <= 5.0 and len(set(noise_x)) == 3
    assert drawn["accel_bias_m_s2"] == list(sensors.accel_bias_m_s2)
    # The same seed: the same world in a fault row; the single-mismatch rows keep the rest default.
    assert world_draw("B747", SCENARIOS["world-bias-3pct"], 7)[0] == sensors
    only_bias, plain, _ = world_draw("B747", SCENARIOS["world-imu-bias"], 7)
    assert only_bias.accel_bias_m_s2 == sensors.accel_bias_m_s2 and only_bias.accel_sigma_m_s2 == 0.01
    assert not plain.probe_sigma and not plain.scale_error
    assert world_draw("B747", world, 8)[0].accel_bias_m_s2 != sensors.accel_bias_m_s2


def test_the_tuned_voter_threshold_is_the_lowest_without_an_alarm(cache):
    """The voter's own rule: a distance confirmed for 1 s needs a threshold; a shorter one does not."""
    from adsmon.core.types import ProbeLayout, StepBatch

    t = np.arange(0.0, 20.0, 0.04)
    tas = np.tile([50.0, 50.5, 51.0], (len(t), 1))
    tas[(t >= 5.0) & (t < 6.2), 2] = 53.0  # 2.5 m/s from the median for 1.2 s: must be tolerated
    tas[(t >= 10.0) & (t < 10.8), 0] = 45.0  # further, but for less than the confirmation time
    n = len(t)
    batch = StepBatch(t, np.zeros((n, 6)), np.zeros((n, 2)), np.ones(n, bool), tas, np.ones((n, 3), bool),
                      np.full(n, 9.81))  # fmt: skip
    layout = ProbeLayout((3, 0, 0))
    need = voter_threshold_needed(batch, layout, 1.0)
    assert need[0] == pytest.approx(2.5) and np.isnan(need[1:]).all()

    def isolations(threshold):
        events = MedianVoter(layout, VoterConfig(tas=threshold)).run(batch).events
        return [(e.variable, e.probe) for e in events if e.kind == "isolated"]

    assert isolations(need[0]) == []
    assert isolations(need[0] - 0.01) == [("tas", 3)]
    # On a world flight the tuned thresholds raise no alarm either (each probe its own noise).
    run = simulated_run(world_campaign(cache_dir=cache), "c172p", "world-noise-high", 3)
    need = voter_threshold_needed(run.batch, run.layout, 1.0)
    assert np.all(need > 0) and need[0] < 5.0 and need[1] < np.radians(2.0)
    exact = MedianVoter(run.layout, VoterConfig(*need)).run(run.batch)
    assert not [e for e in exact.events if e.kind == "isolated"]


def test_a_small_world_campaign_with_the_tuned_voter_and_the_production_path(cache):
    result = CliRunner().invoke(
        cli,
        [
            "evaluate",
            "--world",
            "--quick",
            "--json",
            "--cache-dir",
            cache,
            "--aircraft",
            "c172p",
            "--scenario",
            "world-none",
            "--scenario",
            "world-bias-3pct",
            "--method",
            "median-voter",
            "--method",
            "median-voter-tuned",
        ],
    )
    assert result.exit_code == 0, result.output
    rows = {(r["method"], r["scenario"]): r for r in json.loads(result.output)}
    tuned = rows[("median-voter-tuned", "world-none")]
    assert tuned["false_alarms"] == 0 and tuned["flights"] == 2 and tuned["via_tlog"] == 1
    thresholds = tuned["voter_thresholds"]
    assert 0 < thresholds["tas"] < 5.0 and 0 < thresholds["alpha"] < np.radians(2.0)
    assert rows[("median-voter-tuned", "world-bias-3pct")]["voter_thresholds"] == thresholds
    assert rows[("median-voter", "world-none")]["voter_thresholds"] is None
    assert all(r["model_mismatch_share"] == 0.0 for r in rows.values())  # the voter has no model
    # A 3 % bias on alpha or beta (1.2 deg) is within the 2 deg voter's band; the tuned one finds it.
    plain, sharp = rows[("median-voter", "world-bias-3pct")], rows[("median-voter-tuned", "world-bias-3pct")]
    assert sharp["detected"] == sharp["faults"] == 2 and plain["detected"] <= sharp["detected"]
