"""The scorer on hand-made reports and manifests: hit, miss, false alarm, wrong isolation."""

from __future__ import annotations

import json

import pytest

from adsmon.core.score import score
from adsmon.service import analyze_log

from .conftest import ROOT


def fault(variable, probe, t_start, t_end=None, kind="runaway"):
    return {
        "variable": variable,
        "probe": probe,
        "type": kind,
        "t_start": t_start,
        "t_end": t_end,
        "amplitude": 0.1,
        "params": {},
    }


def iso(t, variable, probe):
    return {"t": t, "kind": "isolated", "variable": variable, "probe": probe}


def test_hit_with_its_delay():
    s = score({"faults": [fault("beta", 1, 60.0)]}, [iso(61.5, "beta", 1)], t_last=100.0)
    assert s["faults"][0]["detected"] and s["faults"][0]["delay_s"] == pytest.approx(1.5)
    assert s["missed"] == 0 and not s["false_alarms"] and s["correct_isolation"] == {"beta": True}


def test_miss_isolation_before_onset_and_after_the_end_do_not_count():
    manifest = {"faults": [fault("alpha", 2, 50.0, 70.0)]}
    events = [iso(40.0, "alpha", 2), iso(80.0, "alpha", 2)]
    s = score(manifest, events, t_last=100.0)
    assert s["missed"] == 1 and not s["faults"][0]["detected"]
    assert [a["t"] for a in s["false_alarms"]] == [40.0, 80.0]  # neither during the fault
    assert not s["wrong_isolations"]


def test_false_alarm_on_a_fault_free_flight():
    s = score({"faults": []}, [iso(12.0, "tas", 3)], t_last=60.0)
    assert s["false_alarms"] == [{"t": 12.0, "variable": "tas", "probe": 3}]
    assert s["missed"] == 0 and s["correct_isolation"] == {}


def test_wrong_isolation_is_the_healthy_probe_voted_out():
    manifest = {"faults": [fault("alpha", 1, 20.0), fault("alpha", 2, 20.0)]}
    events = [iso(21.7, "alpha", 3)]  # what the median voter does in the paper's Fig. 3
    s = score(manifest, events, t_last=60.0)
    assert s["missed"] == 2
    assert s["wrong_isolations"] == [{"t": 21.7, "variable": "alpha", "probe": 3}]
    assert s["correct_isolation"] == {"alpha": False}


def test_common_mode_fault_is_on_every_probe():
    manifest = {"faults": [fault("tas", "all", 30.0)]}
    events = [iso(31.0, "tas", 1), iso(31.2, "tas", 2)]
    s = score(manifest, events, t_last=60.0, probes_per_variable={"tas": 3})
    assert [f["detected"] for f in s["faults"]] == [True, True, False]
    assert s["missed"] == 1 and s["correct_isolation"] == {"tas": False}


@pytest.mark.parametrize("name", ["b747_table1-4", "b747_pitch_nofault"])
def test_samples_score_clean(name):
    log = ROOT / "logs" / f"{name}.tlog"
    manifest = json.loads(log.with_suffix("").with_suffix(".faults.json").read_text())
    report = analyze_log(log)
    s = score(manifest, report["events"], report["time"]["last"])
    assert s["missed"] == 0 and not s["false_alarms"]
    assert all(s["correct_isolation"].values())


def test_a_common_mode_isolation_detects_a_fault_on_every_probe_and_is_three_alarms_without_one():
    triple = {"faults": [{**fault("tas", "all", 30.0), "type": "runaway"}]}
    common = {"t": 41.0, "kind": "isolated", "variable": "tas", "detail": "common_mode"}
    s = score(triple, [common], t_last=60.0)
    assert [f["detected"] for f in s["faults"]] == [True, True, True]
    assert s["faults"][0]["delay_s"] == pytest.approx(11.0)
    assert not s["false_alarms"] and s["correct_isolation"] == {"tas": True}
    # The same event on a fault-free flight blames three healthy probes; probe 0 means the same.
    s = score({"faults": []}, [common, {**common, "t": 50.0, "variable": "beta", "probe": 0}], 60.0)
    assert [(a["variable"], a["probe"]) for a in s["false_alarms"]] == [
        ("tas", 1),
        ("tas", 2),
        ("tas", 3),
        ("beta", 1),
        ("beta", 2),
        ("beta", 3),
    ]


def test_model_mismatch_and_monitoring_events_are_not_alarms_and_mismatch_time_is_their_union():
    events = [
        {"t": 5.0, "kind": "monitoring_started", "reason": "airborne"},
        {"t": 10.0, "kind": "model_mismatch", "variable": "tas", "detail": "imu_bias"},
        {"t": 12.0, "kind": "model_mismatch", "variable": "alpha"},
        {"t": 14.0, "kind": "model_restored", "variable": "tas"},
        {"t": 15.0, "kind": "model_restored", "variable": "alpha"},
        {"t": 40.0, "kind": "model_mismatch", "variable": "beta"},  # never restored: to the end
        {"t": 55.0, "kind": "monitoring_stopped", "reason": "on the ground"},
    ]
    s = score({"faults": []}, events, t_last=60.0)
    assert not s["false_alarms"] and not s["wrong_isolations"]
    assert s["model_mismatch_s"] == pytest.approx(5.0 + 20.0)
    assert score({"faults": []}, [], 60.0)["model_mismatch_s"] == 0.0
