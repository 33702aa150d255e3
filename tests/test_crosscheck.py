"""Airspeed probes with no ground velocity: compared with each other only, never against a model."""

from __future__ import annotations

import dataclasses

import numpy as np

from adsmon.core.assemble import assemble
from adsmon.core.crosscheck import MODEL_NAME, CrossCheck
from adsmon.core.models import engine_for, model_name
from adsmon.core.types import ProbeLayout
from fault_injector.faults import FAULT_TYPES
from fault_injector.inject import BatchInjector

from .conftest import SHARED_LOGS
from .conftest import read_log_cached as read_log

ALFA = SHARED_LOGS / "alfa_2018-07-30-17-36-35.tlog"


def alfa_without_gps():
    assembly = assemble(read_log(ALFA))
    return dataclasses.replace(assembly.batch, velocity=None), assembly.layout


def test_a_pitot_only_source_without_ground_velocity_gets_the_cross_check():
    layout = ProbeLayout((3, 0, 0))
    assert isinstance(engine_for(layout, False), CrossCheck)
    assert model_name(layout, False) == MODEL_NAME


def test_a_lone_pitot_without_gps_is_read_and_never_judged():
    """Before: the five-state model took it, alpha and beta unobserved, and isolated it at once."""
    batch, layout = alfa_without_gps()
    assert layout.counts == (1, 0, 0)
    engine = engine_for(layout, False)
    out = engine.run(batch)
    assert not [e for e in out.events if e.kind in ("isolated", "variable_lost", "model_mismatch")]
    assert engine.counts["air_used"] > 250  # 2.5 Hz over two minutes
    fused = out.fused[np.isfinite(out.fused[:, 0]), 0]
    assert len(fused) > 250 and 10.0 < np.median(fused) < 30.0


def test_three_emulated_pitots_without_gps_a_biased_one_is_isolated_and_only_it():
    batch, layout = alfa_without_gps()
    t0, t1 = float(batch.t[0]), float(batch.t[-1])
    onset = t0 + 0.5 * (t1 - t0)
    clean = BatchInjector(layout, [], seed=4)
    out = CrossCheck(clean.layout).run(clean(batch))
    assert not [e for e in out.events if e.kind == "isolated"]
    bias = FAULT_TYPES["bias"]("tas", 2, onset, None, 0.03)  # 3 % of range
    faulty = BatchInjector(layout, [bias], seed=4)
    out = CrossCheck(faulty.layout).run(faulty(batch))
    isolated = [e for e in out.events if e.kind == "isolated"]
    assert [(e.variable, e.probe) for e in isolated] == [("tas", 2)]
    assert onset <= isolated[0].t < onset + 25.0  # a 50-sample window at 2.5 Hz is 20 s
