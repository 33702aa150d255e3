"""The campaign's pictures say what they draw: every grid names its flights, scenarios and methods."""

from __future__ import annotations

import pytest

from adsmon.evaluate import quick_campaign, run_campaign
from adsmon.sinks.rerun import CAMPAIGN_METRICS, GRID_BAR_CELLS, metric_grid, text_bar


def test_text_bars_are_to_scale():
    assert text_bar(1.0, 1.0) == "\u2588" * GRID_BAR_CELLS
    assert text_bar(0.5, 1.0) == "\u2588" * (GRID_BAR_CELLS // 2)
    assert text_bar(0.0, 1.0) == "" and text_bar(None, 1.0) == "" and text_bar(1.0, 0.0) == ""
    assert len(text_bar(0.51, 1.0)) == GRID_BAR_CELLS // 2 + 1  # an eighth-block beyond the half


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    cache = str(tmp_path_factory.mktemp("flights"))
    return run_campaign(
        quick_campaign(seeds=(1,), scenarios=("table1-2", "none"), workers=1, cache_dir=cache)
    )


@pytest.mark.parametrize("metric", list(CAMPAIGN_METRICS))
def test_each_metric_is_a_labelled_scenario_by_method_grid(rows, metric):
    summaries = [r.summary() for r in rows]
    grid = metric_grid(metric, rows, summaries)
    lines = grid.splitlines()
    assert lines[0] == f"### {CAMPAIGN_METRICS[metric][0]}"
    methods = list(dict.fromkeys(r.method for r in rows))
    assert lines[2] == "| flight | scenario | " + " | ".join(methods) + " |"
    body = lines[4:]
    groups = list(dict.fromkeys((r.flight, r.scenario) for r in rows))
    assert len(body) == len(groups)
    for line, (flight, scenario) in zip(body, groups):
        assert line.startswith(f"| {flight} | {scenario} | ")
        assert line.count("|") == len(methods) + 3
    values = {(r.flight, r.scenario, r.method): x[metric] for r, x in zip(rows, summaries)}
    for (flight, scenario, method), v in values.items():
        cell = body[groups.index((flight, scenario))].split(" | ")[2 + methods.index(method)].rstrip(" |")
        assert cell == "-" if v is None else cell.endswith(format(v, CAMPAIGN_METRICS[metric][1]))
