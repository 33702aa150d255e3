"""Unit conversions of each MAVLink message type, on real bytes packed by pymavlink, against hand values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adsmon.core.assemble import assemble
from adsmon.sources import read_log
from fault_injector.tlog import TlogWriter

G0 = 9.80665


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    path = tmp_path_factory.mktemp("units") / "units.tlog"
    with TlogWriter(path) as w:
        m = w.mav
        w.send(1.0, m.heartbeat_encode(1, 3, 0, 0, 4))  # fixed wing, ArduPilot
        w.send(1.0, m.vfr_hud_encode(20.0, 21.0, 90, 50, 100.0, 0.0))  # no boot time yet: dropped
        w.send(1.0, m.raw_imu_encode(2_000_000, 100, -50, -1000, 1000, -500, 250, 0, 0, 0, 0, 0))
        w.send(1.1, m.scaled_imu2_encode(2001, 0, 0, -2000, 0, 0, 1000, 0, 0, 0, 0))
        w.send(
            1.1, m.highres_imu_encode(2_002_000, 0.5, 0.25, -9.7, 0.01, 0.02, 0.03, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        )
        w.send(1.2, m.attitude_encode(2010, 0.1, -0.2, 1.0, 0.0, 0.0, 0.0))
        w.send(1.2, m.vfr_hud_encode(25.0, 24.0, 90, 50, 100.0, 0.0))
        w.send(1.2, m.airspeed_encode(1, 26.0, 1500, 3.5, 0))
        w.send(1.3, m.aoa_ssa_encode(2_020_000, 4.0, -2.0))
        w.send(1.3, m.named_value_float_encode(2030, b"TAS2", 55.5))
        w.send(1.3, m.named_value_float_encode(2030, b"AOA3", 3.0))
        w.send(1.3, m.named_value_float_encode(2030, b"SSA1", -1.5))
        w.send(1.3, m.named_value_float_encode(2030, b"RPM", 1.5))  # not a probe
        w.send(1.4, m.scaled_pressure_encode(2040, 1013.25, 1.0, 1500, 0))
        w.send(
            1.4, m.global_position_int_encode(2040, 450000000, 70000000, 1234567, 100000, 150, -250, 50, 9000)
        )
        w.send(1.5, m.airspeed_autocal_encode(0, 0, 0, 0, 1.05, 2.0, 0, 0, 0, 0, 0, 0))
        w.send(1.6, m.raw_imu_encode(2_100_000, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
        other = TlogWriter.__new__(TlogWriter)  # a second vehicle on the same link: ignored, counted
        other._file, other.mav = w._file, type(m)(None, srcSystem=7, srcComponent=1)
        other.send(1.5, other.mav.attitude_encode(2050, 1.0, 1.0, 0, 0, 0, 0))
    return read_log(path)


def values(rec, label, kind=None):
    ch = [c for c in rec.channels if c.label == label and (kind is None or c.kind == kind)]
    assert len(ch) == 1, label
    return ch[0]


def test_raw_imu_mg_and_mrad(rec):
    c = values(rec, "RAW_IMU[0]")
    assert len(c) == 2
    assert c.t[0] == pytest.approx(2.0)  # time_usec, boot time
    np.testing.assert_allclose(c.values[0], [0.1 * G0, -0.05 * G0, -G0, 1.0, -0.5, 0.25])


def test_scaled_imu2_and_highres(rec):
    np.testing.assert_allclose(values(rec, "SCALED_IMU2").values[0], [0, 0, -2 * G0, 0, 0, 1.0])
    c = values(rec, "HIGHRES_IMU[0]")
    np.testing.assert_allclose(c.values[0], [0.5, 0.25, -9.7, 0.01, 0.02, 0.03], rtol=1e-6)


def test_attitude_radians(rec):
    c = values(rec, "ATTITUDE")
    assert c.t[0] == pytest.approx(2.010)
    np.testing.assert_allclose(c.values[0], [0.1, -0.2, 1.0], rtol=1e-6)  # roll, pitch, yaw


def test_untimed_messages_take_the_latest_boot_time(rec):
    c = values(rec, "VFR_HUD")
    assert np.isnan(c.t[0])  # before any boot time: dropped by the assembler, counted
    assert c.t[1] == pytest.approx(2.010) and c.values[1, 0] == pytest.approx(25.0)
    assert values(rec, "AIRSPEED[1]").values[0, 0] == pytest.approx(26.0)
    assert values(rec, "AIRSPEED_AUTOCAL").values[0, 0] == pytest.approx(1.05)


def test_angles_degrees_to_radians(rec):
    aoa = values(rec, "AOA_SSA", "alpha")
    ssa = values(rec, "AOA_SSA", "beta")
    assert aoa.values[0, 0] == pytest.approx(math.radians(4.0)) and aoa.estimated  # ArduPilot: an estimate
    assert ssa.values[0, 0] == pytest.approx(math.radians(-2.0))


def test_named_value_float_triplex_convention(rec):
    assert values(rec, "NAMED_VALUE_FLOAT TAS2").values[0, 0] == pytest.approx(55.5)  # m/s, true
    assert values(rec, "NAMED_VALUE_FLOAT AOA3").values[0, 0] == pytest.approx(math.radians(3.0))
    assert values(rec, "NAMED_VALUE_FLOAT SSA1").values[0, 0] == pytest.approx(math.radians(-1.5))
    assert not any("RPM" in c.label for c in rec.channels)


def test_pressure_and_position(rec):
    np.testing.assert_allclose(values(rec, "SCALED_PRESSURE").values[0], [101325.0, 288.15])
    pos = values(rec, "GLOBAL_POSITION_INT", "position")
    np.testing.assert_allclose(pos.values[0], [math.radians(45.0), 1234.567])
    vel = values(rec, "GLOBAL_POSITION_INT", "velocity")
    np.testing.assert_allclose(vel.values[0], [1.5, -2.5, 0.5])


def test_other_systems_are_counted_not_mixed_in(rec):
    assert rec.counts["other_system"] == 1
    assert len(values(rec, "ATTITUDE")) == 1


def test_triplex_channels_win_and_units_reach_the_batch(rec):
    a = assemble(rec)
    assert a.probe_labels == {
        "tas": ["NAMED_VALUE_FLOAT TAS2"],
        "alpha": ["NAMED_VALUE_FLOAT AOA3"],
        "beta": ["NAMED_VALUE_FLOAT SSA1"],
    }
    assert a.imu_label == "RAW_IMU[0]"  # the first IMU seen
    assert a.batch.gravity[0] == pytest.approx(9.80620 - 3.086e-6 * 1234.567, abs=1e-4)  # 45 deg, 1235 m


def test_eas_converted_with_the_autopilots_eas2tas(rec):
    rec2 = type(rec)(rec.source, rec.format, [c for c in rec.channels if c.priority != 0], rec.counts)
    a = assemble(rec2)
    assert a.probe_labels["tas"] == ["AIRSPEED[1]"]  # one physical sensor beats VFR_HUD
    assert a.airspeed_conversion == "e2t (AIRSPEED_AUTOCAL)"
    fresh = a.batch.probes_fresh[:, 0]
    assert a.batch.probes[fresh, 0][0] == pytest.approx(26.0 * 1.05)


def test_isa_and_pressure_conversions():
    from adsmon.core.assemble import isa_density

    assert isa_density(0.0) == pytest.approx(1.225, abs=1e-4)
    assert isa_density(11000.0) == pytest.approx(0.36392, abs=1e-3)
    assert isa_density(3000.0) == pytest.approx(0.90925, abs=1e-3)
