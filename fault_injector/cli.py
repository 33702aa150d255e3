"""The ``fault-injector`` command line (click only: parse options, call the library, set exit codes)."""

from __future__ import annotations

import dataclasses
import shlex
import sys

import click

from adsmon import __version__

from .scenarios import BUILTIN, ScenarioError, load_scenario


def fail(message: str) -> None:
    """One line on stderr, exit code 2."""
    click.echo(f"fault-injector: {message}", err=True)
    sys.exit(2)


def scenario_option(f):
    return click.option(
        "--scenario",
        default="none",
        show_default=True,
        help=f"A built-in scenario ({', '.join(BUILTIN)}) or a scenario .toml file.",
    )(f)


def seed_option(f):
    return click.option("--seed", default=1, show_default=True, help="Seed of every random draw.")(f)


def fault_time_option(default_text: str = "a third of the way"):
    def add(f):
        return click.option(
            "--fault-at",
            type=click.FloatRange(min=0.0),
            default=None,
            help=f"Onset of a built-in scenario's faults, s into the flight [default: {default_text}].",
        )(f)

    return add


def probes_option(f):
    return click.option(
        "--probes", default=3, show_default=True, type=click.IntRange(min=1), help="Probes per variable."
    )(f)


POSITIVE = click.FloatRange(min=0.0, min_open=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fault-injector")
def main() -> None:
    """fault-injector: emulate redundant air-data probes and corrupt some of them.

    \b
    Examples:
      fault-injector simulate --aircraft B747 --scenario perpignan --manoeuvre pitch --out p.tlog
      fault-injector corrupt flight.bin flight_s1.tlog --scenario table1-1 --fault-at 30
      fault-injector proxy udpin:127.0.0.1:14550 udpout:127.0.0.1:14551 --scenario perpignan
    """


@main.command()
@click.option(
    "--aircraft",
    default="B747",
    show_default=True,
    type=click.Choice(["B747", "c172p"]),
    help="JSBSim model.",
)
@scenario_option
@click.option("--seconds", default=60.0, show_default=True, type=POSITIVE, help="Flight length, s.")
@click.option(
    "--manoeuvre",
    default="cruise",
    show_default=True,
    type=click.Choice(["cruise", "pitch", "roll-doublet", "turn", "climb"]),
)
@click.option(
    "--wind", nargs=2, type=float, default=(0.0, 0.0), show_default=True, help="Wind north, east, m/s."
)
@click.option(
    "--settle",
    type=click.FloatRange(min=0.0),
    default=None,
    help="Seconds flown before the recording starts, after the wind comes on (the trim is for "
    "still air) [default: 30 with --wind, else 0].",
)
@click.option(
    "--turbulence",
    default="none",
    show_default=True,
    type=click.Choice(["none", "light", "moderate", "severe"]),
)
@click.option(
    "--imu-rate",
    default=100.0,
    show_default=True,
    type=click.FloatRange(10.0, 1000.0),
    help="IMU (and simulation) rate, Hz.",
)
@click.option(
    "--air-rate",
    default=50.0,
    show_default=True,
    type=click.FloatRange(1.0, 1000.0),
    help="Air-data rate, Hz.",
)
@click.option(
    "--imu-message", default="HIGHRES_IMU", show_default=True, type=click.Choice(["HIGHRES_IMU", "RAW_IMU"])
)
@seed_option
@fault_time_option()
@probes_option
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="The .tlog to write.")
def simulate(
    aircraft,
    scenario,
    seconds,
    manoeuvre,
    wind,
    settle,
    turbulence,
    imu_rate,
    air_rate,
    imu_message,
    seed,
    fault_at,
    probes,
    out,
):
    """Simulate a flight with JSBSim and write a triplex .tlog, OUT.faults.json and OUT.truth.npz.

    Example: fault-injector simulate --aircraft B747 --scenario table1-2 --seconds 120 --out s2.tlog
    """
    import importlib.util

    from adsmon.outputs import OutputError, Outputs

    if importlib.util.find_spec("jsbsim") is None:
        fail("simulate flies the aircraft with JSBSim, which is not installed: pip install 'adsmon[sim]'")
    from .flightlog import SensorSuite, simulated_flight_streams, spec_dict, write_outputs
    from .simulate import FlightSpec, SimulationError
    from .simulate import simulate as fly
    from .triplex import TriplexConfig

    if fault_at is not None and fault_at >= seconds:
        fail(f"--fault-at {fault_at:g}: past the end of a {seconds:g} s flight")
    outputs = Outputs()
    try:
        staged = outputs.staged(out, "--out")
        name, faults = load_scenario(scenario, fault_at if fault_at is not None else seconds / 3)
        spec = FlightSpec(
            aircraft=aircraft,
            seconds=seconds,
            manoeuvre=manoeuvre,
            rate_hz=imu_rate,
            wind_north_m_s=wind[0],
            wind_east_m_s=wind[1],
            turbulence=turbulence,
            settle_s=settle if settle is not None else (30.0 if any(wind) else 0.0),
        )
        sensors = SensorSuite(air_rate_hz=air_rate, imu_message=imu_message)
        triplex = TriplexConfig(n_probes=probes)
        flight = fly(spec)
    except (ScenarioError, SimulationError, OutputError) as exc:
        outputs.discard()
        fail(str(exc))
    except BaseException:
        outputs.discard()
        raise
    from .flightlog import BOOT_OFFSET_S

    # Fault times on the log's own clock: the flight starts BOOT_OFFSET_S after the vehicle booted.
    shifted = [
        dataclasses.replace(
            f, t_start=f.t_start + BOOT_OFFSET_S, t_end=None if f.t_end is None else f.t_end + BOOT_OFFSET_S
        )
        for f in faults
    ]
    streams, truth = simulated_flight_streams(flight, shifted, seed, sensors, triplex)
    command = "fault-injector " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    with outputs:  # the .tlog, manifest and truth appear together, or not at all
        doc = write_outputs(
            staged,
            streams,
            shifted,
            seed,
            imu_message,
            truth,
            scenario=name,
            flight=spec_dict(spec),
            sensors=spec_dict(sensors),
            triplex=spec_dict(triplex),
            command=command,
        )
    click.echo(f"{out}: {seconds:g} s of {aircraft} ({manoeuvre}), {len(doc['faults'])} fault(s) [{name}]")


@main.command()
@click.argument("source", type=click.Path())
@click.argument("out", type=click.Path(dir_okay=False))
@scenario_option
@seed_option
@fault_time_option()
@probes_option
def corrupt(source, out, scenario, seed, fault_at, probes):
    """Copy a log's air data into triplex probes, corrupt some, write a .tlog and OUT.faults.json.

    Fault times are on SOURCE's own clock (with --fault-at: seconds after its first IMU sample).

    Example: fault-injector corrupt flight.bin flight_s1.tlog --scenario table1-1 --fault-at 30
    """
    from adsmon.core.assemble import NotMonitorableError, assemble
    from adsmon.outputs import OutputError, Outputs
    from adsmon.sources import SourceError, read_log

    from .corrupt import corrupt_log
    from .scenarios import check_fits
    from .triplex import TriplexConfig

    outputs = Outputs()
    try:
        staged = outputs.staged(out, "OUT")
        rec = read_log(source)
        assembly = assemble(rec)  # which variables the log carries, and its IMU time span
        t0, t1 = (float(assembly.batch.t[0]), float(assembly.batch.t[-1])) if len(assembly.batch) else (0, 0)
        onset = t0 + (fault_at if fault_at is not None else (t1 - t0) / 3)
        name, faults = load_scenario(scenario, onset)
        check_fits(faults, {v: probes if ls else 0 for v, ls in assembly.probe_labels.items()}, t0, t1, name)
        with outputs:
            doc = corrupt_log(rec, staged, faults, seed, name, TriplexConfig(n_probes=probes))
    except (SourceError, NotMonitorableError, ScenarioError, OutputError) as exc:
        outputs.discard()
        fail(str(exc))
    except BaseException:
        outputs.discard()
        raise
    click.echo(f"{out}: {source} with {len(doc['faults'])} fault(s) [{name}]")


@main.command()
@click.argument("in_link")
@click.argument("out_link")
@scenario_option
@seed_option
@fault_time_option("60 s after the first message")
@probes_option
@click.option("--seconds", type=POSITIVE, default=None, help="Stop after this long (default: until Ctrl-C).")
def proxy(in_link, out_link, scenario, seed, fault_at, probes, seconds):
    """Forward a live MAVLink link with emulated, corrupted probes added (NAMED_VALUE_FLOAT).

    Fault times are seconds after the first message received (--fault-at).

    Example: fault-injector proxy udpin:127.0.0.1:14550 udpout:127.0.0.1:14551 --scenario perpignan
    """
    from adsmon.sources import SourceError
    from adsmon.sources.mavlink import check_connection

    from .proxy import run_proxy
    from .triplex import TriplexConfig

    try:
        check_connection(in_link, "IN_LINK")
        check_connection(out_link, "OUT_LINK")
        name, faults = load_scenario(scenario, fault_at if fault_at is not None else 60.0)
        stats = run_proxy(in_link, out_link, faults, seed, TriplexConfig(n_probes=probes), seconds)
    except (ScenarioError, SourceError, OSError) as exc:
        fail(str(exc))
    click.echo(f"forwarded {stats['forwarded']} messages, added {stats['added']} probe messages [{name}]")
