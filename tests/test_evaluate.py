"""adsmon evaluate --quick: numbers from real simulated runs, scored with DESIGN's rules."""

from __future__ import annotations

import json

from click.testing import CliRunner

from adsmon.cli import main as cli


def test_quick_campaign_adaptive_ekf_isolates_the_pairs_and_the_voter_fails_double_faults():
    result = CliRunner().invoke(cli, ["evaluate", "--quick", "--json"])
    assert result.exit_code == 0, result.output
    rows = {(r["method"], r["scenario"]): r for r in json.loads(result.output)}
    for scenario in ("table1-1", "table1-2", "table1-3", "table1-4"):
        ekf = rows[("adaptive-ekf", scenario)]
        assert ekf["detected"] == ekf["faults"] > 0 and ekf["correct"] == ekf["variables"]
        assert ekf["false_alarms"] == 0
        voter = rows[("median-voter", scenario)]
        assert voter["detected"] == 0  # two probes failing alike win the vote
    assert rows[("median-voter", "table1-2")]["false_alarms"] > 0  # it votes out the healthy probe
    assert all(r["false_alarms"] == 0 for (m, s), r in rows.items() if s == "none")


def test_markdown_table():
    result = CliRunner().invoke(cli, ["evaluate", "--quick"])
    assert result.exit_code == 0 and result.output.startswith("| method | scenario |")
