"""The ``adsmon`` command line (click only: parse options, call the library, set exit codes).

Exit codes: 0 the run went through (faults or not), 1 a fault was detected and
``--fail-on-fault`` was given, 2 bad input (one line on stderr, naming the file and the problem).
Shell completion: ``eval "$(_ADSMON_COMPLETE=bash_source adsmon)"`` (zsh_source, fish_source).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import traceback
from pathlib import Path

import click

from . import __version__


def fail(message: str) -> None:
    """One line on stderr, exit code 2."""
    click.echo(f"adsmon: {message}", err=True)
    sys.exit(2)


def _viewer_blocked(sinks: list) -> bool:
    """A sink has a thread still blocked inside Rerun (RerunSink.blocked_threads)."""
    return any(getattr(sink, "blocked_threads", lambda: [])() for sink in sinks)


def end_past_blocked_viewer(sinks: list, code: int = 0) -> None:
    """Exit now, without interpreter finalization, if a Rerun thread is still blocked on a viewer.

    Every output is closed by then; finalizing with such a thread can abort the process (see
    RerunSink.blocked_threads).
    """
    if _viewer_blocked(sinks):
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe must not skip the exit
                stream.flush()
        os._exit(code)


@contextlib.contextmanager
def past_blocked_viewer(sinks: list):
    """The command's end, however it ends (its exit code, a failure, Ctrl-C), past a blocked viewer."""
    try:
        yield
    except SystemExit as exc:
        end_past_blocked_viewer(sinks, exc.code if isinstance(exc.code, int) else 1)
        raise
    except BaseException:
        if _viewer_blocked(sinks):
            traceback.print_exc()
            end_past_blocked_viewer(sinks, 1)
        raise
    end_past_blocked_viewer(sinks)


def user_errors():
    from fault_injector.scenarios import ScenarioError

    from .core.assemble import NotMonitorableError
    from .core.config import ConfigError
    from .fleet.db import FleetDatabaseError
    from .fleet.tasks import ClusterError
    from .sources import SourceError

    return (SourceError, NotMonitorableError, ConfigError, ScenarioError, ClusterError, FleetDatabaseError)


# -- shared options ------------------------------------------------------------------------------
def inject_options(f):
    f = click.option(
        "--inject",
        metavar="SCENARIO",
        default=None,
        help="Emulate 3 probes per variable and add a built-in scenario's faults "
        "(table1-1..4, perpignan, triple-pitot, none).",
    )(f)
    f = click.option(
        "--faults",
        "faults_file",
        type=click.Path(dir_okay=False),
        default=None,
        help="Emulate 3 probes per variable and add the faults of this scenario .toml.",
    )(f)
    f = click.option(
        "--fault-at",
        type=click.FloatRange(min=0.0),
        default=None,
        help="Onset of --inject's faults, s after the first IMU sample [default: a third of the log; "
        "live: 60 s].",
    )(f)
    f = click.option(
        "--seed", type=int, default=1, show_default=True, help="Seed of the injected noise and faults."
    )(f)
    return f


def config_options(f):
    f = click.option(
        "--config",
        "config_file",
        type=click.Path(dir_okay=False),
        default=None,
        help="Engine tuning (TOML): windows, thresholds, noise levels.",
    )(f)
    f = click.option(
        "--imu", default=None, help="IMU to use by label (RAW_IMU[0], IMU[1], ...); default the first."
    )(f)
    return f


def output_options(report_help: str):
    def add(f):
        f = click.option(
            "--save", type=click.Path(dir_okay=False), default=None, help="Write a Rerun recording (.rrd)."
        )(f)
        f = click.option("--report", type=click.Path(), default=None, help=report_help)(f)
        return click.option("--spawn", is_flag=True, help="Open Rerun's native viewer.")(f)

    return add


def cluster_options(f):
    f = click.option(
        "--bind",
        default="127.0.0.1",
        show_default=True,
        help="Address of the scheduler, workers and dashboard that --scheduler local starts.",
    )(f)
    f = click.option(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="Run the tasks on the Dask scheduler at ADDRESS (tcp://HOST:8786), or 'local': a Dask "
        "cluster of local processes that adsmon starts [default: local processes, no Dask].",
    )(f)
    return f


def _setup(config_file, imu, inject, faults_file, fault_at, seed):
    from .config import load_config
    from .core.assemble import AssemblyOptions
    from .service import Injection

    config = load_config(config_file)
    options = AssemblyOptions(imu=imu)
    if inject and faults_file:
        raise click.UsageError("give --inject or --faults, not both")
    scenario = inject or faults_file
    injection = Injection(scenario, fault_at, seed) if scenario else None
    if faults_file and not Path(faults_file).exists():
        fail(f"{faults_file}: no such scenario file")
    return config, options, injection


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="adsmon")
def main() -> None:
    """adsmon: air-data sensor monitor (fault detection and isolation of airspeed, AoA, sideslip).

    \b
    Examples:
      adsmon analyze logs/b747_perpignan_pitch.tlog --save report.rrd --report report.json
      adsmon inspect flight.bin
      adsmon run udpin:0.0.0.0:14550 --spawn --report live.json
      adsmon evaluate --quick
    """


@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path())
@inject_options
@config_options
@output_options("Write the JSON report (with several logs: a folder, one report per log).")
@click.option(
    "--csv", "csv_path", type=click.Path(dir_okay=False), default=None, help="Write every step as CSV."
)
@click.option("--fail-on-fault", is_flag=True, help="Exit 1 when a probe was isolated (for fleet scripts).")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON instead of the summary.")
@cluster_options
@click.option(
    "--task-timeout",
    metavar="SECONDS",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Seconds one log may take; a log over it is reported and the rest goes on (a Dask cluster: "
    "without --scheduler, one of local processes is started).",
)
@click.option(
    "--db",
    "db_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Keep every log's results in this fleet database (SQLite); logs already there with the same "
    "file and configuration are skipped.",
)
def analyze(
    logs,
    inject,
    faults_file,
    fault_at,
    seed,
    config_file,
    imu,
    save,
    report,
    spawn,
    csv_path,
    fail_on_fault,
    as_json,
    scheduler,
    bind,
    task_timeout,
    db_path,
):
    """Post-flight analysis of a log (.tlog, dataflash .bin/.log, .ulg), or of many in parallel.

    Prints which probes were isolated, when and for how long; --report writes the JSON report,
    --save a Rerun recording, --csv every step. Logs may be paths, folders or fsspec URLs
    (s3://bucket/logs/, file:///data/x.tlog); many logs run one task per log on local processes or
    on a Dask cluster (--scheduler), into the fleet database (--db).

    Example: adsmon analyze logs/b747_perpignan_pitch.tlog --save report.rrd --report report.json
    """
    one = Path(logs[0])
    fleet_options = scheduler or task_timeout or db_path
    progress = None
    if sys.stderr.isatty() and len(logs) == 1 and one.is_file() and not fleet_options:
        # Shown before the library is imported (seconds on a first run): within a second of starting.
        progress = PhaseProgress()
        progress("reading", 0, one.stat().st_size)
    from .fleet.tasks import find_sources, is_url
    from .outputs import OutputError, Outputs
    from .service import analyze_log

    outputs = Outputs()
    try:
        config, options, injection = _setup(config_file, imu, inject, faults_file, fault_at, seed)
        paths = find_sources(list(logs))
        fleet = len(paths) != 1 or Path(logs[0]).is_dir() or is_url(logs[0]) or bool(fleet_options)
        if fleet and (save or csv_path or spawn):
            raise click.UsageError("--save, --csv and --spawn take one local log (without --scheduler, --db)")
        if fleet:
            report_dir = outputs.folder(report, "--report")
        else:
            report_file = outputs.file(report, "--report")
            save_file = outputs.file(save, "--save")
            csv_file = outputs.file(csv_path, "--csv")
    except (*user_errors(), OutputError) as exc:
        outputs.discard()
        if progress is not None:
            progress.close()
        fail(str(exc))
    except BaseException:
        outputs.discard()
        if progress is not None:
            progress.close()
        raise
    if fleet:
        from .fleet import FleetSettings, run_fleet

        settings = FleetSettings(scheduler=scheduler, task_timeout_s=task_timeout, bind=bind)
        try:
            run = run_fleet(paths, config, options, injection, settings, report_dir, db_path)
        except user_errors() as exc:
            fail(str(exc))
        results = [outcome.as_tuple() for outcome in run.outcomes]
        _fleet_summary(results, run.skipped, db_path)
        bad = any(err for _, _, err in results)
        faulty = any(rep and rep["isolations"] for _, rep, _ in results)
        sys.exit(2 if bad else 1 if fail_on_fault and faulty else 0)
    sinks = []
    with past_blocked_viewer(sinks):
        with outputs:  # renamed into place only if the whole analysis went through
            if save_file or spawn:
                from .sinks.rerun import RerunSink

                sinks.append(RerunSink(save=save_file, spawn=spawn))
            if csv_file:
                from .sinks.report import CsvSink

                sinks.append(CsvSink(csv_file))
            try:
                result = analyze_log(
                    paths[0], config, options, injection, sinks, report_path=report_file, progress=progress
                )
            except user_errors() as exc:
                outputs.discard()
                fail(str(exc))
            finally:
                if progress is not None:
                    progress.close()
        if as_json:
            click.echo(json.dumps(result, indent=1, default=str))
        else:
            for line in summary_lines(result):
                click.echo(line)
        if fail_on_fault and result["isolations"]:
            sys.exit(1)


class PhaseProgress:
    """Progress on the terminal, one click progress bar per phase (``progress(phase, done, total)``).

    Written to a copy of the terminal's stderr, so that it still shows while a reader captures
    the process's own stderr (pymavlink's compiled dataflash indexer prints there).
    """

    def __init__(self) -> None:
        self._file = os.fdopen(os.dup(sys.stderr.fileno()), "w", buffering=1)
        self._bar = None
        self._phase = None
        self._done = 0

    def __call__(self, phase: str, done: int, total: int) -> None:
        if phase == self._phase and self._bar is not None:
            self._bar.length = max(total, 1)
        else:
            self._finish_bar()
            self._phase, self._done = phase, 0
            self._bar = click.progressbar(
                length=max(total, 1),
                label=f"{phase:<10}",
                file=self._file,
                show_pos=phase != "reading",
                show_eta=False,
            )
            self._bar.__enter__()
        if done > self._done:
            self._bar.update(done - self._done)
            self._done = done

    def _finish_bar(self) -> None:
        if self._bar is not None:
            self._bar.render_finish()
            self._bar = None

    def close(self) -> None:
        """End the last bar and release the terminal copy (safe to call twice)."""
        if self._file is not None:
            self._finish_bar()
            self._file.close()
            self._file = None


def _progress(unit: str = "steps"):
    bar = PhaseProgress()

    def show(done: int, total: int) -> None:
        bar(unit, done, total)
        if done >= total:
            bar.close()

    return show


#: What a source counts when it loses data, as the summary says it.
SOURCE_LOSSES = {
    "source_airspeed_reported_unhealthy": "airspeed samples the autopilot flagged unhealthy",
    "source_bad_data": "stretches of bytes that were not valid MAVLink",
    "source_other_system": "messages from other systems",
    "source_parse_errors": "parser errors",
    "source_corrupt_stretches": "corrupt stretches of the file skipped",
    "source_malformed_messages": "malformed messages",
}


def data_quality_line(report: dict) -> str:
    """How much of the log was read and everything that was dropped, in one line."""
    c = report["counts"]
    cov = report.get("coverage") or {}
    parts = []
    if cov:
        parts.append(f"IMU steps cover {cov['imu_covered_s']:.1f} s of the {cov['log_span_s']:.1f} s logged")
    lost = [
        (v, key[len("dropped_") :].replace("_", " ")) for key, v in c.items() if key.startswith("dropped_")
    ]
    lost += [(c[key], what) for key, what in SOURCE_LOSSES.items() if c.get(key)]
    lost = [(v, what) for v, what in lost if v]
    parts.append("dropped: " + ", ".join(f"{v} {what}" for v, what in lost) if lost else "nothing dropped")
    return "  data: " + "; ".join(parts)


def summary_lines(report: dict) -> list[str]:
    """A short human summary of a report (times on the vehicle's clock, then since the first IMU step)."""
    c = report["counts"]
    t = report["time"]
    span = (t["last"] - t["first"]) if t["first"] is not None and t["last"] is not None else 0.0
    span = t.get("seconds", span)  # boot sessions on their own clocks: the sum of their spans
    probes = ", ".join(f"{v} x{len(ls)}" for v, ls in report["probes"].items() if ls)
    lines = [
        f"{report['source']}: {span:.1f} s, {c['imu']} IMU steps ({report['imu']}), probes: {probes}",
        f"  airspeed: {report['airspeed_conversion']}; rejected {c['rejected']}, gaps {c['gaps']}",
        data_quality_line(report),
    ]
    lines += [f"  note: {n}" for n in report["notes"]]
    if not report["isolations"]:
        lines.append("  no probe isolated")

    def into(record: dict, key: str) -> str:
        since = record.get(f"{key}_since_start_s")
        return f" [{since:.2f} s in]" if since is not None else ""

    for iso in report["isolations"]:
        until = f"until {iso['to']:.2f} s{into(iso, 'to')}" if iso["to"] is not None else "to the end"
        lines.append(
            f"  {iso['variable']} probe {iso['probe']}: isolated at {iso['from']:.2f} s{into(iso, 'from')}, "
            f"{until} ({iso['seconds']:.1f} s)"
        )
    said = (
        "variable_lost",
        "variable_restored",
        "filter_reset",
        "data_gap",
        "model_mismatch",
        "model_restored",
    )
    for e in report["events"]:
        if e["kind"] in said:
            what = f"  {e['kind']} {e.get('variable', '')}".rstrip()
            lines.append(f"{what} at {e['t']:.2f} s{into(e, 't')}")
        elif e["kind"] in ("monitoring_started", "monitoring_stopped"):
            lines.append(
                f"  {e['kind'].replace('_', ' ')} at {e['t']:.2f} s{into(e, 't')} ({e.get('detail', '')})"
            )
    lines += _estimated_lines(report.get("estimated", {}))
    return lines


def _estimated_lines(estimated: dict) -> list[str]:
    """What the engine learnt from the data: probe noise and the IMU biases."""
    units = {"tas": "m/s", "alpha": "deg", "beta": "deg"}
    noise = [
        f"{v} {' '.join(f'{s:.3g}' for s in sig)} {units[v]}"
        for v, sig in estimated.get("noise_sigma", {}).items()
    ]
    lines = [f"  estimated probe noise: {'; '.join(noise)}"] if noise else []
    bias = estimated.get("imu_bias")
    if bias:
        accel = " ".join(f"{b:+.3f}" for b in bias["accel_m_s2"])
        gyro = " ".join(f"{b:+.3f}" for b in bias["gyro_deg_s"])
        lines.append(f"  estimated IMU bias: accel {accel} m/s^2, gyro {gyro} deg/s")
    return lines


def _fleet_summary(results, skipped: list[str] = (), db_path: str | None = None) -> None:
    if skipped:
        click.echo(
            f"skipped {len(skipped)} of {len(skipped) + len(results)} logs: already in {db_path} "
            "(same file, same configuration)"
        )
    if not results:
        return
    click.echo(f"{'log':<48} {'seconds':>8} {'isolated':>9}  result")
    for path, report, error in results:
        name = Path(path).name[:48]
        if error:
            click.echo(f"{name:<48} {'-':>8} {'-':>9}  error: {error}")
            continue
        t = report["time"]
        span = t["last"] - t["first"] if t["last"] is not None else 0.0
        isolated = sorted({f"{i['variable']}{i['probe']}" for i in report["isolations"]})
        click.echo(f"{name:<48} {span:>8.1f} {len(isolated):>9}  {' '.join(isolated) or 'ok'}")


@main.command()
@click.argument("connection")
@inject_options
@config_options
@output_options("Write the JSON report when the run ends.")
@click.option("--connect", "connect_url", default=None, help="Stream to a running Rerun viewer (gRPC URL).")
@click.option("--serve-web", is_flag=True, help="Serve Rerun's web viewer on 127.0.0.1 (--bind to change).")
@click.option("--bind", default="127.0.0.1", show_default=True, help="Address of --serve-web's servers.")
@click.option(
    "--web-port",
    type=click.IntRange(1, 65535),
    default=None,
    help="Port of --serve-web's page [default: a free one, printed].",
)
@click.option(
    "--grpc-port",
    type=click.IntRange(1, 65535),
    default=None,
    help="gRPC port of --serve-web's server or --spawn's viewer [default: a free one].",
)
@click.option(
    "--system-id",
    type=click.IntRange(1, 255),
    default=None,
    help="Monitor this MAVLink system [default: the one whose HEARTBEAT is an aircraft's].",
)
@click.option(
    "--reorder-window",
    type=click.FloatRange(0.0, 10.0),
    default=1.0,
    show_default=True,
    help="Seconds within which late messages are put back in order, as offline (each step waits as long).",
)
@click.option("--alert", is_flag=True, help="Send a STATUSTEXT (WARNING) on the link at each isolation.")
@click.option("--baud", default=57600, show_default=True, help="Serial baud rate.")
@click.option(
    "--quiet-after", default=2.0, show_default=True, help="Seconds of silence that make a data_gap."
)
@click.option(
    "--seconds", type=float, default=None, help="Stop after this long (default: Ctrl-C or SIGTERM)."
)
def run(
    connection,
    inject,
    faults_file,
    fault_at,
    seed,
    config_file,
    imu,
    save,
    report,
    spawn,
    connect_url,
    serve_web,
    bind,
    web_port,
    grpc_port,
    system_id,
    reorder_window,
    alert,
    baud,
    quiet_after,
    seconds,
):
    """Tail a live MAVLink link and run the FDI at the IMU rate.

    CONNECTION is a pymavlink connection string: udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:PORT,
    tcpin:HOST:PORT or a serial device. The vehicle is the system whose HEARTBEAT is an aircraft's
    (--system-id to choose). The link may go quiet or drop: adsmon reports a data_gap and re-opens
    it. Ctrl-C or SIGTERM writes the .rrd and the report and exits 0; losing the viewer never
    stops the run.

    Example: adsmon run udpin:127.0.0.1:14550 --save live.rrd --report live.json --alert
    """
    import time

    # First of all: a Ctrl-C or SIGTERM from now on ends the run with its report and exit 0,
    # even while the kernel loads or before anything monitorable has arrived.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    deadline = None if seconds is None else time.monotonic() + seconds

    from .outputs import OutputError, Outputs
    from .service import run_live
    from .sources.mavlink import check_connection

    outputs = Outputs()
    try:
        check_connection(connection)
        config, options, injection = _setup(config_file, imu, inject, faults_file, fault_at, seed)
        report = outputs.file(report, "--report")
        save = outputs.file(save, "--save")
    except (*user_errors(), OutputError) as exc:
        outputs.discard()
        fail(str(exc))

    def status(text: str) -> None:
        click.echo(f"adsmon: {text}", err=True)

    sinks = []
    if save or spawn or connect_url or serve_web:
        from .sinks.rerun import RerunSink

        sinks.append(
            RerunSink(
                save=save,
                spawn=spawn,
                connect=connect_url,
                serve_web=serve_web,
                bind=bind,
                web_port=web_port,
                grpc_port=grpc_port,
                live=True,
                on_notice=status,
            )
        )
    with past_blocked_viewer(sinks):
        try:
            with outputs:  # the files (temporary until now) are renamed into place when the run ends
                result = run_live(
                    connection,
                    config,
                    options,
                    injection,
                    sinks,
                    report_path=report,
                    should_stop=lambda: (
                        stop.is_set() or (deadline is not None and time.monotonic() > deadline)
                    ),
                    alert=alert,
                    quiet_s=quiet_after,
                    baud=baud,
                    on_status=status,
                    system_id=system_id,
                    reorder_s=reorder_window,
                )
        except user_errors() as exc:
            fail(str(exc))
        for line in summary_lines(result):
            click.echo(line)


@main.command()
@click.argument("log", type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="Print as JSON.")
def inspect(log, as_json):
    """Which messages and rates a log holds, and whether adsmon can monitor it (what is missing if not).

    Example: adsmon inspect flight.bin
    """
    from .service import inspect_log

    try:
        info = inspect_log(log)
    except user_errors() as exc:
        fail(str(exc))
    if as_json:
        click.echo(json.dumps(info, indent=1))
        return
    click.echo(f"{info['source']} ({info['format']})")
    for c in info["channels"]:
        rate = f"{c['rate_hz']:.1f} Hz" if c["rate_hz"] else "-"
        click.echo(f"  {c['kind']:<9} {c['label']:<26} {c['samples']:>8} samples  {rate}")
    for key, value in sorted(info["counts"].items()):
        click.echo(f"  {key}: {value}")
    if info["monitorable"]:
        probes = ", ".join(f"{v}: {', '.join(ls)}" for v, ls in info["probes"].items() if ls)
        click.echo(f"monitorable: yes ({info['imu']}; {probes}; airspeed {info['airspeed_conversion']})")
        click.echo(f"model: {info['model']}")
    else:
        click.echo(f"monitorable: no ({info['missing']})")
    for n in info["notes"]:
        click.echo(f"  note: {n}")


def _require_jsbsim(command: str) -> None:
    """One line instead of an ImportError deep in a worker: JSBSim is the ``sim`` extra."""
    import importlib.util

    if importlib.util.find_spec("jsbsim") is None:
        fail(
            f"{command} flies simulated flights with JSBSim, which is not installed: "
            "pip install 'adsmon[sim]'"
        )


def _default_cache_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return str(Path(base) / "adsmon" / "flights")


@main.command()
@click.option("--quick", is_flag=True, help="Table 1, Perpignan and a fault-free pitch on the B747, 2 seeds.")
@click.option(
    "--world",
    is_flag=True,
    help="The world-mismatch rows instead (rotating Earth, IMU biases and noise, probe noise, "
    "trajectories, turbulence, gust fronts); with --quick a few of them on both aircraft, 2 seeds.",
)
@click.option(
    "--tlog-every",
    type=click.IntRange(min=0),
    default=None,
    help="Seeds that are multiples of N go through a .tlog and read_log/assemble [default: 25 with "
    "--world, else 0 = none].",
)
@click.option(
    "--seeds",
    default=50,
    show_default=True,
    type=click.IntRange(min=1),
    help="Seeds per scenario and flight.",
)
@click.option("--scenario", "scenarios", multiple=True, help="Only this scenario (repeatable).")
@click.option(
    "--aircraft",
    "aircraft",
    multiple=True,
    help="Only this simulated aircraft, repeatable (B747, c172p; NAME:pitot: airspeed probes and GPS only).",
)
@click.option(
    "--method",
    "methods",
    multiple=True,
    help="Only this method (repeatable): adaptive-ekf, plain-ekf, median-voter, median-voter-tuned, "
    "px4-airspeed-validator, ardupilot-airspeed-health; adaptive-ekf-airspeed: the adaptive EKF "
    "scored on airspeed alone, as those two are [default: all but adaptive-ekf-airspeed].",
)
@click.option(
    "--real-log",
    "real_logs",
    multiple=True,
    type=click.Path(exists=True, dir_okay=False),
    help="Add rows for a real log, its airspeed (and vanes) triplex-emulated (repeatable).",
)
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1), help="Processes.")
@click.option(
    "--cache-dir",
    type=click.Path(file_okay=False),
    default=None,
    help="Where simulated flights are kept [default: $XDG_CACHE_HOME/adsmon/flights].",
)
@click.option("--no-cache", is_flag=True, help="Fly every flight again and keep none.")
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="Tuning of the EKFs (TOML).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the rows as JSON.")
@click.option(
    "--save",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the tables and bar charts per metric into a Rerun recording (.rrd).",
)
@cluster_options
def evaluate(
    quick,
    world,
    tlog_every,
    seeds,
    scenarios,
    aircraft,
    methods,
    real_logs,
    workers,
    cache_dir,
    no_cache,
    config_file,
    as_json,
    save,
    scheduler,
    bind,
):
    """Detection quality of every method: simulated flights and real logs, faults and fault-free.

    Monte Carlo over scenarios and seeds (faulty probes, variable and onset drawn per seed),
    scored with DESIGN.md's rules: missed detection rate, detection delay (median, 95th
    percentile, DTP = delay / t_max per fault type), false alarms per flight hour and the share of
    flights with any, correct isolation, the RMS error of the value given (the estimate once settled,
    else the fused value) against the truth from the first fault on (the same stretch for every
    method), and the share of flight time in model mismatch. Methods: the adaptive EKF, the plain
    3-channel EKF, the median voter with a 1 s
    confirmation (5 m/s, 2 deg) and the same voter tuned (per flight kind and variable, the lowest
    threshold with no alarm on the campaign's fault-free flights), and what drone autopilots run
    today: PX4's airspeed validation (px4-airspeed-validator) and ArduPilot's airspeed health checks
    (ardupilot-airspeed-health), which judge airspeed probes only (their rows: the runs with an
    airspeed fault or none). Prints a summary and the full table (markdown), or JSON. With
    --scheduler, each flight and scenario (every seed) is a task on a Dask cluster.

    Examples: adsmon evaluate --quick; adsmon evaluate --world --quick
    """
    from .config import load_config
    from .evaluate import (
        KNOWN_METHODS,
        SCENARIOS,
        Campaign,
        markdown_table,
        quick_campaign,
        summary_table,
        world_campaign,
    )
    from .outputs import OutputError, Outputs

    _require_jsbsim("adsmon evaluate")
    for option, given, known in (("--scenario", scenarios, SCENARIOS), ("--method", methods, KNOWN_METHODS)):
        unknown = [g for g in given if g not in known]
        if unknown:
            fail(f"{option} {unknown[0]}: unknown (known: {', '.join(known)})")
    for name in aircraft:
        if (
            name.split(":")[0] not in ("B747", "c172p")
            or name.count(":") > 1
            or name.endswith(":")
            or (":" in name and not name.endswith(":pitot"))
        ):
            fail(f"--aircraft {name}: unknown (B747, c172p, or NAME:pitot)")
    outputs = Outputs()
    try:
        save = outputs.file(save, "--save")
        chosen = {"seeds": (1, 2) if quick else tuple(range(1, seeds + 1))}
        if tlog_every is not None:
            chosen["tlog_every"] = tlog_every
        if scenarios:
            chosen["scenarios"] = scenarios
        if aircraft:
            chosen["aircraft"] = aircraft
        if methods:
            chosen["methods"] = methods
        chosen.update(
            real_logs=real_logs,
            workers=max(1, workers),
            cache_dir=None if no_cache else (cache_dir or _default_cache_dir()),
            config=load_config(config_file),
        )
        if world:
            campaign = world_campaign(quick, **chosen)
        else:
            campaign = quick_campaign(**chosen) if quick else Campaign(**chosen)
        progress = _progress("tasks") if sys.stderr.isatty() else None
        from .fleet import FleetSettings, run_campaign_on

        settings = FleetSettings(scheduler=scheduler, workers=max(1, workers), bind=bind)
        rows = run_campaign_on(campaign, settings, progress)  # a ValueError in here is a bug: it must show
    except (*user_errors(), OutputError) as exc:
        outputs.discard()
        fail(str(exc))
    except BaseException:
        outputs.discard()
        raise
    with outputs:
        if save:
            from .sinks.rerun import save_campaign

            save_campaign(save, rows, summary_table(rows), markdown_table(rows))
    if as_json:
        click.echo(json.dumps([r.summary() for r in rows], indent=1))
    else:
        click.echo(summary_table(rows))
        click.echo()
        click.echo(markdown_table(rows))


@main.command()
@click.option("--seconds", default=60.0, show_default=True, help="Length of the synthetic flight, s.")
@click.option("--seed", default=7, show_default=True, help="Noise seed.")
def demo(seconds: float, seed: int) -> None:
    """The paper's Figure 3 on a synthetic flight: a double runaway on AoA probes 1 and 2.

    Runs the adaptive EKF, the plain 3-channel EKF and the median voter, and prints what each
    isolated and how far its AoA estimate ends from the truth.

    Example: adsmon demo --seconds 60
    """
    from .demo import fig3_comparison

    for line in fig3_comparison(seconds, seed):
        click.echo(line)


@main.group()
def fleet() -> None:
    """The fleet database that ``adsmon analyze --db`` fills: what was found, per vehicle and probe.

    Example: adsmon fleet summary --db fleet.sqlite --days 30 --csv probes.csv
    """


@fleet.command("summary")
@click.option("--db", "db_path", required=True, type=click.Path(dir_okay=False), help="The fleet database.")
@click.option(
    "--days",
    metavar="N",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Only the logs whose file is dated within the last N days [default: all].",
)
@click.option(
    "--csv", "csv_path", type=click.Path(dir_okay=False), default=None, help="Also write it as CSV."
)
def fleet_summary(db_path, days, csv_path):
    """Which vehicle's which probe was isolated how often (each log once, injected runs left out).

    A vehicle is the folder its logs are in (FLEET/VEHICLE/LOG), with the MAVLink system id the
    logs give; one line per vehicle and isolated probe ("none" when no probe was isolated).

    Example: adsmon fleet summary --db fleet.sqlite --days 30 --csv probes.csv
    """
    from .fleet.db import FleetDatabase, FleetDatabaseError, summary_lines, write_summary_csv
    from .outputs import OutputError, Outputs

    if not Path(db_path).is_file():
        fail(f"--db {db_path}: no such database (adsmon analyze --db makes one)")
    outputs = Outputs()
    try:
        csv_file = outputs.file(csv_path, "--csv")
        with FleetDatabase(db_path) as db:
            rows = db.summary(days)
    except (FleetDatabaseError, OutputError) as exc:
        outputs.discard()
        fail(str(exc))
    with outputs:
        if csv_file:
            write_summary_csv(rows, csv_file)
    for line in summary_lines(rows):
        click.echo(line)
