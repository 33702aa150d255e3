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
from adsmon.evaluate import SCENARIOS, Campaign, flight_spec, run_campaign, simulated_run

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
    # After isolation the adaptive EKF's fused airspeed stays near the truth; the others follow the pair.
    assert rows[("adaptive-ekf", "table1-3")]["rms_tas_m_s"] < 0.3
    assert rows[("plain-ekf", "table1-3")]["rms_tas_m_s"] > 1.0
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
