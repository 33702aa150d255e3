"""fault_injector: the fault library, scenarios, triplex emulation (pure parts)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fault_injector.faults import (
    RANGE,
    Bias,
    Corruptor,
    Drift,
    Dropout,
    ExtraNoise,
    Oscillation,
    Runaway,
    ScaleFactor,
    Spikes,
    Stuck,
)
from fault_injector.scenarios import BUILTIN, ScenarioError, builtin, load_scenario
from fault_injector.triplex import TriplexConfig, TriplexEmulator

from .conftest import SHARED_LOGS
from .conftest import read_log_cached as read_log

T = np.arange(0, 20, 0.01)
ALPHA = 0.05 + 0.02 * np.sin(T)  # a moving clean signal, rad
SPAN = RANGE["alpha"][1] - RANGE["alpha"][0]


def corrupt(fault, probe=1, t=T, clean=ALPHA):
    return Corruptor([fault], seed=3).apply("alpha", probe, t, clean)


def test_nothing_changes_before_t_start_or_after_t_end():
    values, present = corrupt(Bias("alpha", 1, 5.0, 10.0, amplitude=0.1))
    off = (T < 5.0) | (T >= 10.0)
    np.testing.assert_array_equal(values[off], ALPHA[off])
    np.testing.assert_allclose(values[~off] - ALPHA[~off], 0.1 * SPAN)
    assert present.all()


def test_oscillation_amplitude_and_frequency():
    values, _ = corrupt(Oscillation("alpha", 1, 2.0, amplitude=0.03, frequency_hz=0.5))
    delta = (values - ALPHA)[T >= 2.0]
    assert np.max(np.abs(delta)) == pytest.approx(0.03 * SPAN, rel=1e-3)
    zero_crossings = np.sum(np.diff(np.sign(delta[1:])) != 0)
    assert zero_crossings == pytest.approx(2 * 0.5 * 18, abs=2)


def test_runaway_ramps_then_holds():
    values, _ = corrupt(Runaway("alpha", 1, 2.0, amplitude=0.33, ramp_s=2.0))
    delta = values - ALPHA
    assert delta[T == 3.0][0] == pytest.approx(0.5 * 0.33 * SPAN, rel=1e-6)
    np.testing.assert_allclose(delta[T >= 4.0], 0.33 * SPAN)


def test_extra_noise_sigma():
    values, _ = corrupt(ExtraNoise("alpha", 1, 0.0, amplitude=0.03))
    assert np.std(values - ALPHA) == pytest.approx(0.03 * SPAN, rel=0.05)


def test_stuck_freezes_at_the_onset_value_even_across_chunks():
    fault = Stuck("alpha", 1, 5.0)
    whole, _ = corrupt(fault)
    np.testing.assert_allclose(whole[T >= 5.0], ALPHA[T >= 5.0][0], rtol=0, atol=1e-15)
    c = Corruptor([fault], seed=3)
    parts = [c.apply("alpha", 1, T[i : i + 333], ALPHA[i : i + 333])[0] for i in range(0, len(T), 333)]
    np.testing.assert_array_equal(np.concatenate(parts), whole)


def test_drift_scale_spikes_dropout():
    drift, _ = corrupt(Drift("alpha", 1, 0.0, amplitude=0.01, over_s=10.0))
    assert (drift - ALPHA)[T == 10.0][0] == pytest.approx(0.01 * SPAN)
    scaled, _ = corrupt(ScaleFactor("alpha", 1, 0.0, factor=1.5))
    np.testing.assert_allclose(scaled, 1.5 * ALPHA)
    spikes, _ = corrupt(Spikes("alpha", 1, 0.0, amplitude=0.2, rate_hz=2.0))
    hits = np.abs(spikes - ALPHA) > 0
    assert 20 <= hits.sum() <= 60  # about 2 per second over 20 s
    np.testing.assert_allclose(np.abs(spikes - ALPHA)[hits], 0.2 * SPAN)
    _, present = corrupt(Dropout("alpha", 1, 5.0, 6.0))
    assert (~present).sum() == 100 and not present[(T >= 5.0) & (T < 6.0)].any()


def test_random_faults_are_seeded_and_chunk_invariant():
    for fault in (
        ExtraNoise("alpha", 1, 0.0, amplitude=0.01),
        Spikes("alpha", 1, 0.0, amplitude=0.1, rate_hz=3),
    ):
        whole = Corruptor([fault], seed=9).apply("alpha", 1, T, ALPHA)[0]
        again = Corruptor([fault], seed=9).apply("alpha", 1, T, ALPHA)[0]
        np.testing.assert_array_equal(whole, again)
        c = Corruptor([fault], seed=9)
        parts = np.concatenate(
            [c.apply("alpha", 1, T[i : i + 1], ALPHA[i : i + 1])[0] for i in range(len(T))]
        )
        np.testing.assert_allclose(parts, whole)
        other = Corruptor([fault], seed=10).apply("alpha", 1, T, ALPHA)[0]
        assert not np.array_equal(other, whole)


def test_common_mode_fault_hits_every_probe_and_others_none():
    c = Corruptor([Bias("tas", None, 0.0, amplitude=0.1)], seed=1)
    for probe in (1, 2, 3):
        np.testing.assert_allclose(c.apply("tas", probe, T, np.full(len(T), 200.0))[0], 230.0)
    np.testing.assert_array_equal(c.apply("alpha", 1, T, ALPHA)[0], ALPHA)


def test_manifest_entries_follow_design():
    entry = Runaway("beta", 1, 60.0, amplitude=0.33, ramp_s=2.0).manifest()
    assert entry == {
        "variable": "beta",
        "probe": 1,
        "type": "runaway",
        "t_start": 60.0,
        "t_end": None,
        "amplitude": 0.33,
        "params": {"ramp_s": 2.0},
    }
    assert Bias("tas", None, 1.0).manifest()["probe"] == "all"


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_scenarios(name):
    faults = builtin(name, 20.0)
    assert all(f.t_start == 20.0 for f in faults)
    if name.startswith("table1") or name == "perpignan":
        assert sorted({f.probe for f in faults}) == [1, 2]  # double faults, as in the paper


def test_table1_amplitudes():
    assert {(f.variable, f.type, f.amplitude) for f in builtin("table1-2", 0)} == {("beta", "runaway", 0.33)}
    assert {(f.variable, f.amplitude) for f in builtin("table1-4", 0)} == {("alpha", 0.04), ("tas", 0.04)}


def test_toml_scenario(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(
        '[[fault]]\nvariable = "alpha"\nprobe = 1\ntype = "stuck"\nt_start = 30.0\nt_end = 50.0\n'
        '[[fault]]\nvariable = "tas"\nprobe = "all"\ntype = "drift"\nt_start = 10\namplitude = 0.02\n'
        "[fault.params]\nover_s = 30.0\n"
    )
    name, faults = load_scenario(str(path), 0.0)
    assert name == "mine"
    assert isinstance(faults[0], Stuck) and faults[0].t_end == 50.0
    assert isinstance(faults[1], Drift) and faults[1].probe is None and faults[1].over_s == 30.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[[fault]]\nvariable = "alpha"\ntype = "stuck"\n', "fault 1: missing 't_start'"),
        ('[[fault]]\nvariable = "gamma"\ntype = "stuck"\nt_start = 1\n', "invalid variable 'gamma'"),
        ('[[fault]]\nvariable = "tas"\ntype = "melt"\nt_start = 1\n', "invalid type 'melt'"),
        ('[[fault]]\nvariable = "tas"\ntype = "bias"\nt_start = 1\nprobe = 0\n', "invalid probe 0"),
        ('[[fault]]\nvariable = "tas"\ntype = "bias"\nt_start = 1\ncolour = 2\n', "unknown key 'colour'"),
        (
            '[[fault]]\nvariable = "tas"\ntype = "bias"\nt_start = 1\n[fault.params]\nramp_s = 1\n',
            "no parameter 'ramp_s'",
        ),
        (
            '[[fault]]\nvariable = "tas"\ntype = "bias"\nt_start = 5\nt_end = 1\n',
            "t_end must be after t_start",
        ),
        ("faults = 1\n", "unknown key 'faults'"),
        ("[[fault]\n", "not valid TOML"),
    ],
)
def test_invalid_scenarios_are_one_line_errors(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path), 0.0)
    assert message in str(info.value) and str(path) in str(info.value) and "\n" not in str(info.value)


def test_unknown_builtin():
    with pytest.raises(ScenarioError, match="unknown scenario 'table9'"):
        load_scenario("table9", 0.0)


def test_triplex_probes_have_independent_noise_bias_and_lag():
    cfg = TriplexConfig(n_probes=3, bias={"tas": (0.0, 0.5, 0.0)}, lag_s={"tas": (0.0, 0.0, 0.5)})
    em = TriplexEmulator(cfg, Corruptor([]), seed=2)
    t = np.arange(0, 60, 0.02)
    truth = np.where(t < 30, 100.0, 110.0)
    values, present = em.probes("tas", t, truth)
    assert values.shape == (3, len(t)) and present.all()
    resid = values - truth
    assert np.std(resid[0]) == pytest.approx(0.1, rel=0.1)
    assert np.mean(resid[1][t < 29]) == pytest.approx(0.5, abs=0.02)
    assert abs(np.corrcoef(resid[0], resid[1])[0, 1]) < 0.1  # independent
    i = np.searchsorted(t, 30.5)
    assert values[2, i] == pytest.approx(110 - 10 * math.exp(-1), abs=0.4)  # lag of 0.5 s


def test_the_injector_keeps_the_landed_state_heading_and_gps_velocity_of_a_real_log():
    # ArduPilot's SITL log says when the plane is on the ground (STAT): the emulated pitots replace
    # the logged one, and the ground phase the engine reads from the log stays as it was.
    from adsmon.core.assemble import assemble
    from adsmon.core.config import EngineConfig
    from fault_injector.inject import BatchInjector

    assembly = assemble(read_log(SHARED_LOGS / "ardupilot_plane_sitl_flight_simtruth.bin"), EngineConfig())
    batch = assembly.batch
    assert batch.landed is not None and batch.landed.any() and not batch.landed.all()
    onset = float(np.median(batch.t))
    injector = BatchInjector(assembly.layout, [Bias("tas", 2, onset, None, 0.03)], seed=1)
    out = injector(batch)
    assert out.probes.shape == (len(batch), 3) and injector.layout.counts == (3, 0, 0)
    kept_fields = [f.name for f in dataclasses.fields(batch) if f.name not in ("probes", "probes_fresh")]
    assert {"landed", "heading", "velocity"} <= set(kept_fields)
    for name in kept_fields:
        kept, given = getattr(out, name), getattr(batch, name)
        assert (kept is None) == (given is None), name
        if given is not None:
            np.testing.assert_array_equal(kept, given, err_msg=name)
