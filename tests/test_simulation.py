"""Real JSBSim flights: the truth satisfies eqs. 12-16; the CLI writes triplex logs adsmon reads."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest
from click.testing import CliRunner
from pymavlink import mavutil

from adsmon.core.assemble import assemble
from adsmon.core.kinematics import state_derivative
from fault_injector.cli import main as cli
from fault_injector.scenarios import builtin
from fault_injector.simulate import FlightSpec, SimulationError, simulate

from .conftest import read_log_cached as read_log


def integrate(flight):
    """RK4 on eqs. 12-16 with the exact simulated inputs; the worst error against the truth."""
    x = flight.state[0].copy()
    u, g, worst = flight.imu, flight.gravity, np.zeros(5)
    for k in range(1, len(flight.t)):
        dt = flight.t[k] - flight.t[k - 1]
        um = 0.5 * (u[k - 1] + u[k])
        k1 = state_derivative(x, u[k - 1], g)
        k2 = state_derivative(x + 0.5 * dt * k1, um, g)
        k3 = state_derivative(x + 0.5 * dt * k2, um, g)
        k4 = state_derivative(x + dt * k3, u[k], g)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        worst = np.maximum(worst, np.abs(x - flight.state[k]))
    return worst


@pytest.mark.parametrize(
    ("aircraft", "manoeuvre"),
    [("B747", "pitch"), ("B747", "turn"), ("c172p", "roll-doublet"), ("c172p", "climb")],
)
def test_simulated_truth_satisfies_the_kinematics_over_60_s(aircraft, manoeuvre):
    """Stated tolerance over 60 s open loop: 0.05 m/s and 0.2 deg (a unit, sign or frame error in
    the specific force or the rates gives metres per second and degrees within a second)."""
    flight = simulate(FlightSpec(aircraft=aircraft, seconds=60.0, manoeuvre=manoeuvre))
    assert np.ptp(flight.state[:, 1:], axis=0).max() > np.radians(1.0)  # it did manoeuvre
    worst = integrate(flight)
    assert worst[0] < 0.05
    assert np.all(np.degrees(worst[1:]) < 0.2), np.degrees(worst[1:])
    # Level flight at trim reads about -g on z (specific force, FRD).
    assert flight.imu[0, 2] == pytest.approx(-flight.gravity * np.cos(flight.state[0, 4]), rel=0.02)


def test_a_settled_constant_wind_keeps_the_kinematics_exact():
    """The trim is for still air: switched on at t = 0 the wind is a step gust (13 deg of sideslip
    on the c172p); blowing for 30 s before the recording it is the constant wind eqs. 12-16 allow."""
    windy = dict(aircraft="c172p", seconds=60.0, wind_north_m_s=15.0, wind_east_m_s=-10.0)
    settled = simulate(FlightSpec(**windy, settle_s=30.0))
    worst = integrate(settled)
    assert worst[0] < 0.05 and np.all(np.degrees(worst[1:]) < 0.2), worst
    assert abs(np.degrees(settled.state[0, 2])) < 1.0  # weathervaned into the wind
    step = simulate(FlightSpec(**windy))
    assert abs(np.degrees(step.state[0, 2])) > 10.0  # the crosswind hits a still-air trim


def test_turbulence_and_wind_change_the_flight():
    calm = simulate(FlightSpec(aircraft="c172p", seconds=20.0))
    rough = simulate(FlightSpec(aircraft="c172p", seconds=20.0, turbulence="severe", wind_north_m_s=10.0))
    assert np.std(rough.state[:, 1]) > 5 * np.std(calm.state[:, 1])
    groundspeed = np.linalg.norm(rough.ground_velocity[:, :2], axis=1)
    assert not np.allclose(groundspeed, rough.state[:, 0], atol=1.0)


def test_unflyable_requests_are_one_line_errors():
    with pytest.raises(SimulationError, match="unknown aircraft"):
        simulate(FlightSpec(aircraft="Zeppelin"))
    with pytest.raises(SimulationError, match="cannot trim"):
        simulate(FlightSpec(aircraft="c172p", altitude_m=12000.0, seconds=5.0))


def test_simulate_command_writes_a_triplex_log_its_manifest_and_truth(tmp_path):
    out = tmp_path / "b747_s2.tlog"
    args = [
        "simulate",
        "--aircraft",
        "B747",
        "--scenario",
        "table1-2",
        "--seconds",
        "30",
        "--imu-rate",
        "50",
        "--air-rate",
        "25",
        "--seed",
        "1",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "b747_s2.faults.json").read_text())
    assert doc["seed"] == 1 and doc["range"]["beta"] == [-0.35, 0.35]
    assert [(f["variable"], f["probe"], f["type"]) for f in doc["faults"]] == [
        ("beta", 1, "runaway"),
        ("beta", 2, "runaway"),
    ]
    t_fault = doc["faults"][0]["t_start"]
    truth = np.load(tmp_path / "b747_s2.truth.npz")
    a = assemble(read_log(out))
    assert a.layout.counts == (3, 3, 3)
    assert a.probe_labels["beta"] == [f"NAMED_VALUE_FLOAT SSA{i}" for i in (1, 2, 3)]
    assert a.imu_label == "HIGHRES_IMU[0]"
    assert a.batch.t[0] == pytest.approx(truth["t"][0]) and t_fault == pytest.approx(
        truth["t"][0] + 10.0, abs=0.05
    )
    beta_true = np.interp(a.batch.t, truth["t"], truth["beta"])
    late = a.batch.t > t_fault + 2.0
    for probe, faulty in ((1, True), (2, True), (3, False)):
        col = a.layout.column("beta", probe)
        fresh = a.batch.probes_fresh[:, col] & late
        err = np.abs(a.batch.probes[fresh, col] - beta_true[fresh])
        assert (np.median(err) > 0.2) == faulty  # 33 % of 0.7 rad
    tas_true = np.interp(a.batch.t, truth["t"], truth["tas"])
    fresh = a.batch.probes_fresh[:, 0]
    assert np.std(a.batch.probes[fresh, 0] - tas_true[fresh]) == pytest.approx(0.1, rel=0.25)


def test_raw_imu_option_quantises_to_mg(tmp_path):
    out = tmp_path / "raw.tlog"
    result = CliRunner().invoke(
        cli,
        ["simulate", "--aircraft", "c172p", "--seconds", "5", "--imu-message", "RAW_IMU", "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    a = assemble(read_log(out))
    assert a.imu_label == "RAW_IMU[0]"
    mg = 9.80665 / 1000
    np.testing.assert_allclose(a.batch.imu[:, :3] / mg, np.round(a.batch.imu[:, :3] / mg), atol=1e-6)


def test_corrupt_a_real_log(shared_logs, tmp_path):
    source = shared_logs / "alfa_2018-07-30-17-36-35.tlog"
    out = tmp_path / "alfa_s3.tlog"
    result = CliRunner().invoke(
        cli, ["corrupt", str(source), str(out), "--scenario", "table1-3", "--fault-at", "60"]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "alfa_s3.faults.json").read_text())
    original = assemble(read_log(source))
    a = assemble(read_log(out))
    assert a.layout.counts == (3, 0, 0)
    assert doc["faults"][0]["t_start"] == pytest.approx(original.batch.t[0] + 60.0)
    assert len(a.batch) == len(original.batch)  # the IMU passes through
    np.testing.assert_allclose(a.batch.imu, original.batch.imu, atol=1e-5)
    late = a.batch.t > doc["faults"][0]["t_start"]
    spread = [np.std(np.diff(a.batch.probes[a.batch.probes_fresh[:, c] & late, c])) for c in range(3)]
    assert spread[0] > 3 and spread[1] > 3 and spread[2] < 3  # 3 % of 300 m/s noise on probes 1 and 2


def test_corrupt_refuses_bad_input_in_one_line(tmp_path):
    result = CliRunner().invoke(cli, ["corrupt", str(tmp_path / "nope.bin"), str(tmp_path / "o.tlog")])
    assert result.exit_code == 2 and "no such file" in result.output and result.output.count("\n") == 1


def test_proxy_adds_corrupted_probes_to_a_live_udp_link(shared_logs):
    ports = []
    for _ in range(2):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    p_in, p_out = ports
    receiver = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_out}")
    stats = {}
    faults = builtin("table1-3", 0.0)  # extra noise on TAS probes 1 and 2 from the first message
    from fault_injector.proxy import run_proxy
    from fault_injector.triplex import TriplexConfig

    from .replay import rx_queue

    stop = threading.Event()
    proxy = threading.Thread(
        target=lambda: stats.update(
            run_proxy(
                f"udpin:127.0.0.1:{p_in}",
                f"udpout:127.0.0.1:{p_out}",
                faults,
                1,
                TriplexConfig(),
                should_stop=stop.is_set,
            )
        ),
        daemon=True,
    )
    got = []

    def receive():  # read as it comes (a socket left unread fills up and drops datagrams)
        while True:
            m = receiver.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                got.append(m)
            elif stop.is_set() and not proxy.is_alive():
                return  # the proxy has ended and nothing more came

    reader = threading.Thread(target=receive, daemon=True)
    reader.start()
    proxy.start()
    end = time.monotonic() + 60
    while rx_queue(p_in) is None and time.monotonic() < end:  # until the proxy listens
        time.sleep(0.02)
    log = mavutil.mavlink_connection(str(shared_logs / "alfa_2018-07-30-17-36-35.tlog"))
    sent = 0
    kinds = ["RAW_IMU", "ATTITUDE", "VFR_HUD", "AIRSPEED_AUTOCAL", "GLOBAL_POSITION_INT"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        while sent < 600 and (m := log.recv_match(type=kinds)) is not None:
            s.sendto(m.get_msgbuf(), ("127.0.0.1", p_in))
            sent += 1
            if sent % 20 == 0:
                time.sleep(0.003)

    def all_back():
        names = [m.name for m in got if m.get_type() == "NAMED_VALUE_FLOAT"]
        n_vfr = sum(m.get_type() == "VFR_HUD" for m in got)
        forwarded = sum(m.get_type() in kinds for m in got)
        return forwarded >= sent and all(names.count(f"TAS{p}") >= n_vfr for p in (1, 2, 3))

    end = time.monotonic() + 60  # everything forwarded and added has come back, or a generous bound
    while not all_back() and time.monotonic() < end:
        time.sleep(0.05)
    stop.set()
    proxy.join(5)
    reader.join(5)  # and whatever the proxy sent before it ended is read too
    names = [m.name for m in got if m.get_type() == "NAMED_VALUE_FLOAT"]
    vfr = [m for m in got if m.get_type() == "VFR_HUD"]
    assert stats["forwarded"] == sent
    assert len(vfr) > 5 and names.count("TAS1") == names.count("TAS3") == len(vfr)
    tas = {
        n: [m.value for m in got if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == n]
        for n in ("TAS1", "TAS3")
    }
    assert np.std(np.diff(tas["TAS1"])) > 3 * np.std(np.diff(tas["TAS3"]))  # probe 1 noisy, probe 3 not
    assert all(m.get_srcSystem() == 1 for m in got if m.get_type() == "NAMED_VALUE_FLOAT")


def test_the_rotating_wgs84_earth_moves_the_aircraft_and_its_gyros_see_the_earth_turn():
    """JSBSim's own planet: the longitude advances at V / (R cos lat) and the gyros read the
    inertial rates (Earth rate 7.3e-5 rad/s plus transport rate), which the flat planet has not."""
    flat = simulate(FlightSpec(aircraft="B747", seconds=20.0))
    round_ = simulate(FlightSpec(aircraft="B747", seconds=20.0, earth="wgs84"))
    assert np.ptp(flat.longitude) == 0.0
    expected = 247.0 * 20.0 / (6.39e6 * np.cos(np.radians(52.0)))
    assert np.ptp(round_.longitude) == pytest.approx(expected, rel=0.05)
    assert np.linalg.norm(flat.imu[:, 3:], axis=1).mean() < 1e-5
    assert 7e-5 < np.linalg.norm(round_.imu[:, 3:], axis=1).mean() < 5e-4
    with pytest.raises(SimulationError, match="unknown earth"):
        FlightSpec(earth="disc")


def test_a_gust_front_steps_the_wind_by_5_m_s_over_1_s_and_moves_the_airspeed():
    spec = FlightSpec(aircraft="c172p", seconds=16.0, heading_deg=0.0, gust_at_s=10.0, gust_north_m_s=5.0)
    flight = simulate(spec)
    before, during, after = np.searchsorted(flight.t, [9.9, 10.5, 11.2])
    np.testing.assert_allclose(flight.wind[before], [0.0, 0.0, 0.0])
    assert 1.0 < flight.wind[during, 0] < 4.0
    np.testing.assert_allclose(flight.wind[after], [5.0, 0.0, 0.0])
    # A tailwind of 5 m/s arriving within a second: the airspeed drops by nearly as much.
    assert flight.state[before, 0] - flight.state[after, 0] > 3.5


def test_turbulence_seeds_give_distinct_realisations_and_the_same_seed_the_same_one():
    one = simulate(FlightSpec(aircraft="c172p", seconds=5.0, turbulence="light", turbulence_seed=1))
    two = simulate(FlightSpec(aircraft="c172p", seconds=5.0, turbulence="light", turbulence_seed=2))
    again = simulate(FlightSpec(aircraft="c172p", seconds=5.0, turbulence="light", turbulence_seed=1))
    assert np.abs(one.state[:, 0] - two.state[:, 0]).max() > 0.2
    np.testing.assert_array_equal(one.state, again.state)


def test_imu_errors_bias_walk_vibration_scale_and_a_lagged_gps():
    from fault_injector.flightlog import SensorSuite, imu_errors, lagged

    t = np.arange(0.0, 60.0, 0.02)
    sensors = SensorSuite(
        accel_bias_m_s2=(0.2, -0.1, 0.05),
        gyro_bias_rad_s=(0.001, 0.0, -0.002),
        accel_scale_error=(0.01, 0.0, -0.02),
        vibration_m_s2=(0.0, 0.3, 0.0),
        vibration_hz=15.0,
    )
    additive, scale = imu_errors(t, sensors, np.random.default_rng(1))
    np.testing.assert_allclose(additive[:, [0, 2, 3, 5]].mean(axis=0), [0.2, 0.05, 0.001, -0.002], atol=2e-3)
    np.testing.assert_allclose(scale[:3], [1.01, 1.0, 0.98])
    y = additive[:, 1] - additive[:, 1].mean()
    assert np.std(y) == pytest.approx(0.3, rel=0.05)
    spectrum = np.abs(np.fft.rfft(y)) ** 2
    freq = np.fft.rfftfreq(len(y), 0.02)
    assert abs(freq[np.argmax(spectrum)] - 15.0) < 1.0  # narrow-band, at its frequency
    walked, _ = imu_errors(
        t, SensorSuite(accel_bias_walk=0.005, accel_sigma_m_s2=0.0), np.random.default_rng(2)
    )
    assert np.std(walked[-500:, 0] - walked[:500, 0].mean()) > 0.002  # the bias wandered
    step = lagged(t, (t >= 10.0).astype(float)[:, None], 0.4)[:, 0]
    assert step[np.searchsorted(t, 10.4)] == pytest.approx(1 - np.exp(-1), abs=0.05)


def test_each_probe_its_own_noise_and_scale_error():
    from fault_injector.faults import Corruptor
    from fault_injector.triplex import TriplexConfig, TriplexEmulator

    config = TriplexConfig(probe_sigma={"tas": (0.03, 0.1, 0.5)}, scale_error={"tas": (0.0, 0.01, -0.005)})
    t = np.arange(0.0, 100.0, 0.04)
    values, _ = TriplexEmulator(config, Corruptor([]), seed=3).probes("tas", t, np.full(len(t), 200.0))
    np.testing.assert_allclose(values.std(axis=1), [0.03, 0.1, 0.5], rtol=0.05)
    np.testing.assert_allclose(values.mean(axis=1), [200.0, 202.0, 199.0], atol=0.03)
    assert config.noise("alpha", 2) == config.sigma["alpha"]  # no probe noise given: the variable's


def test_a_c172p_takes_off_from_the_runway_and_its_log_says_when_it_left_the_ground(tmp_path):
    """Standing with brakes on, the roll, rotation and the climb; the .tlog carries
    EXTENDED_SYS_STATE (on the ground, then in the air) as an autopilot sends it."""
    from fault_injector.flightlog import SensorSuite, simulated_flight_streams, write_triplex_tlog
    from fault_injector.triplex import TriplexConfig

    flight = simulate(FlightSpec(aircraft="c172p", seconds=40.0, manoeuvre="takeoff", manoeuvre_at_s=3.0))
    standing = flight.t < 3.0
    assert flight.on_ground[standing].all() and flight.state[standing, 0].max() < 1.0
    lift_off = flight.t[np.argmax(~flight.on_ground)]
    assert 10.0 < lift_off < 30.0 and not flight.on_ground[flight.t > lift_off + 1.0].any()
    assert flight.state[-1, 0] > 30.0 and flight.altitude[-1] > 20.0
    with pytest.raises(SimulationError, match="no take-off for B747"):
        simulate(FlightSpec(aircraft="B747", manoeuvre="takeoff", seconds=5.0))
    streams, _ = simulated_flight_streams(flight, [], 1, SensorSuite(air_rate_hz=25.0), TriplexConfig())
    path = tmp_path / "takeoff.tlog"
    write_triplex_tlog(path, streams)
    conn = mavutil.mavlink_connection(str(path))
    landed = []
    while (msg := conn.recv_match(type="EXTENDED_SYS_STATE")) is not None:
        landed.append(msg.landed_state)
    assert landed[0] == 1 and landed[-1] == 2 and len(landed) == len(streams.t_slow)
    assert landed.index(2) == int(np.argmax(~streams.extra["landed"]))
