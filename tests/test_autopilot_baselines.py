"""The PX4 and ArduPilot baselines do what their documentation says, on the campaign's own flights.

Each case is a fault-free simulated c172p flight with airspeed probes and GPS (the campaign's
``c172p:pitot`` batch), its first pitot triplex-emulated by the fault injector with one fault.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from adsmon.cli import main as cli
from adsmon.core.autopilot_baselines import (
    ArduPilotAirspeedHealth,
    ArduPilotConfig,
    Px4AirspeedValidator,
    Px4Config,
)
from adsmon.core.types import ProbeLayout, StepBatch
from adsmon.evaluate import (
    AIRSPEED_EKF,
    AIRSPEED_ONLY,
    AUTOPILOT_METHODS,
    Campaign,
    _score_run,
    simulated_run,
)
from fault_injector.faults import Bias, Stuck, span

ONSET_S = 15.0  # after the first step


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("flights"))


@pytest.fixture(scope="module")
def clean(cache):
    """The campaign's fault-free pitot-only c172p batch (GPS ground velocity, 3 pitots)."""
    run = simulated_run(Campaign(cache_dir=cache), "c172p:pitot", "none", 1)
    assert run.batch.velocity is not None and run.layout.counts == (3, 0, 0)
    return run.batch


def with_fault(batch: StepBatch, fault_of) -> tuple[StepBatch, ProbeLayout, float]:
    """The batch's first pitot triplex-emulated with ``fault_of(t_onset)``; and the onset."""
    from fault_injector.inject import BatchInjector

    one = StepBatch(
        batch.t,
        batch.imu,
        batch.attitude,
        batch.attitude_fresh,
        batch.probes[:, :1],
        batch.probes_fresh[:, :1],
        batch.gravity,
        batch.velocity,
        batch.landed,
    )
    onset = float(batch.t[0]) + ONSET_S
    injector = BatchInjector(ProbeLayout((1, 0, 0)), [fault_of(onset)], seed=3)
    return injector(one), injector.layout, onset


def events(out, kind=None):
    return [e for e in out.events if kind is None or e.kind == kind]


def test_px4_data_stuck_check_flags_a_frozen_pitot_after_its_timeout(clean):
    batch, layout, onset = with_fault(clean, lambda t0: Stuck("tas", 2, t0))
    out = Px4AirspeedValidator(layout).run(batch)
    (stuck,) = events(out)
    assert (stuck.kind, stuck.probe, stuck.detail) == ("isolated", 2, "data_stuck")
    timeout = Px4Config().data_stuck_s
    assert timeout < stuck.t - onset <= timeout + 0.1  # DATA_STUCK_TIMEOUT, then the next sample
    assert not out.isolated[batch.t < stuck.t, 1].any() and out.isolated[-1, 1]
    # The selector stays on sensor 1; ArduPilot, judging consistency with the wind, sees nothing.
    assert (out.weight[batch.probes_fresh[:, 0], 0] == 1.0).all()
    assert not events(ArduPilotAirspeedHealth(layout).run(batch))


def test_px4_innovation_check_fails_once_the_integrator_fills_and_not_below_its_threshold(clean):
    c = Px4Config()
    # 10 m/s: the exceedance over ASPD_FS_INNOV (5 m/s) fills ASPD_FS_INTEG (10 m) in 2 s, and the
    # failing check invalidates the sensor after ASPD_FS_T_STOP (1 s) more.
    batch, layout, onset = with_fault(clean, lambda t0: Bias("tas", 1, t0, None, 10.0 / span("tas")))
    (flagged,) = events(Px4AirspeedValidator(layout).run(batch))
    assert (flagged.kind, flagged.probe, flagged.detail) == ("isolated", 1, "innovation")
    expected = c.fs_integ / (10.0 - c.fs_innov) + c.fs_t_stop
    assert abs((flagged.t - onset) - expected) < 0.4, flagged.t - onset
    # 4 m/s stays under ASPD_FS_INNOV: never integrated, never flagged (blind by design).
    batch, layout, _ = with_fault(clean, lambda t0: Bias("tas", 1, t0, None, 4.0 / span("tas")))
    assert not events(Px4AirspeedValidator(layout).run(batch))


def test_ardupilot_disables_a_sensor_after_a_few_seconds_and_reenables_it_about_30_s_later(clean):
    c = ArduPilotConfig()
    batch, layout, onset = with_fault(clean, lambda t0: Bias("tas", 1, t0, t0 + 8.0, 15.0 / span("tas")))
    health = ArduPilotAirspeedHealth(layout)
    out = health.run(batch)
    disabled, enabled = events(out)
    assert (disabled.kind, disabled.probe, disabled.detail) == ("isolated", 1, "ekf_consistency")
    # 0.9^n < 0.1 at the 22nd bad check, one every 200 ms: 4.4 s.
    bad_checks = int(np.ceil(np.log(c.disable_below) / np.log(c.decay)))
    assert bad_checks == 22
    assert abs((disabled.t - onset) - bad_checks * c.check_period_s) <= c.check_period_s + 1e-6
    # Back once the probability passes 0.95, growing 2 % a check: from 0.9^40 after 8 s of bad
    # checks, 148 good checks (29.6 s) after the fault ends.
    assert (enabled.kind, enabled.probe) == ("readmitted", 1)
    p_low = c.decay ** round(8.0 / c.check_period_s)
    good = int(np.ceil(np.log((1 - c.reenable_above) / (1 - p_low)) / np.log(c.grow)))
    assert 25.0 < good * c.check_period_s < 32.0
    assert abs((enabled.t - (onset + 8.0)) - good * c.check_period_s) <= 2 * c.check_period_s + 1e-6
    # While sensor 1 was disabled, sensor 2 was the airspeed.
    between = (batch.t > disabled.t) & (batch.t < enabled.t) & batch.probes_fresh[:, 1]
    assert (out.weight[between, 1] == 1.0).all()
    assert health.health_probability[0] > c.reenable_above


def test_ardupilot_has_two_sensors_a_third_is_never_judged(clean):
    batch, layout, _ = with_fault(clean, lambda t0: Bias("tas", 3, t0, None, 15.0 / span("tas")))
    assert not events(ArduPilotAirspeedHealth(layout).run(batch))
    assert events(Px4AirspeedValidator(layout).run(batch), "isolated")[0].probe == 3


def test_vanes_are_passed_through_never_judged_and_vane_only_runs_are_not_scored(cache):
    from adsmon.core.config import EngineConfig

    run = simulated_run(Campaign(cache_dir=cache), "B747", "perpignan", 1)
    assert run.batch.velocity is None and run.gps is not None  # vanes: the EKFs use no GPS
    batch = StepBatch(**{**vars(run.batch), "velocity": run.gps})
    for method in (Px4AirspeedValidator, ArduPilotAirspeedHealth):
        out = method(run.layout).run(batch)
        assert all(e.variable == "tas" for e in out.events)
        alpha = run.layout.variable_index == 1
        fresh = batch.probes_fresh[:, alpha].all(axis=1)
        np.testing.assert_allclose(out.fused[fresh, 1], np.median(batch.probes[fresh][:, alpha], axis=1))
    for method in AUTOPILOT_METHODS:
        assert _score_run(method, run, EngineConfig()) is None  # the stuck vanes are not theirs
    assert _score_run("adaptive-ekf", run, EngineConfig()) is not None


def test_evaluate_accepts_the_baselines_and_gives_them_airspeed_rows_only(cache):
    args = ["evaluate", "--quick", "--json", "--cache-dir", cache]
    for scenario in ("table1-2", "table1-3", "clean-pitch"):
        args += ["--scenario", scenario]
    for method in AIRSPEED_ONLY:
        args += ["--method", method]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    rows = {(r["method"], r["scenario"]): r for r in json.loads(result.output)}
    # table1-2 is a sideslip runaway: not theirs, no row.
    assert set(rows) == {(m, s) for m in AIRSPEED_ONLY for s in ("table1-3", "clean-pitch")}
    assert rows[(AIRSPEED_EKF, "table1-3")]["detected"] == 4
    for method in AIRSPEED_ONLY:
        assert rows[(method, "table1-3")]["faults"] == 4  # two pitots, two seeds
        assert rows[(method, "table1-3")]["rms_alpha_deg"] is None
        assert rows[(method, "clean-pitch")]["false_alarms"] == 0
