"""Every input checked where it enters (option, key or file named, exit 2, one line), every output
path checked before the work and written atomically (nothing partial left behind)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from adsmon.cli import main as adsmon
from adsmon.core.config import ConfigError, config_from_mapping
from adsmon.service import Injection, analyze_many
from fault_injector.cli import main as fault_injector

from .conftest import ROOT

SAMPLE = ROOT / "logs" / "b747_perpignan_pitch.tlog"  # 100.02 .. 160.00 s on its own clock


def one_line_exit_2(result, *words):
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 or lines[0].startswith("Usage:"), result.output
    assert "Traceback" not in result.output
    for word in words:
        assert word in result.output, result.output
    return result.output


def leftovers(folder):
    return sorted(p.name for p in folder.rglob("*"))


# -- outputs ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--save", "/proc/x.rrd"], "--save /proc/x.rrd"),
        (["--csv", "/proc/x.csv"], "--csv /proc/x.csv"),
        (["--report", "/proc/x.json", "--save", "p.rrd"], "--report /proc/x.json"),
        (["--save", "p.rrd", "--report", "/proc/x.json"], "--report /proc/x.json"),
    ],
)
def test_an_unwritable_output_fails_before_the_work_and_leaves_nothing(tmp_path, monkeypatch, args, named):
    monkeypatch.chdir(tmp_path)
    out = one_line_exit_2(CliRunner().invoke(adsmon, ["analyze", str(SAMPLE), *args]), named)
    assert "cannot write there" in out
    assert leftovers(tmp_path) == []  # no p.rrd, no .part


def test_a_folder_given_for_the_report_file_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing").mkdir()
    one_line_exit_2(
        CliRunner().invoke(adsmon, ["analyze", str(SAMPLE), "--report", "existing"]), "is a folder"
    )
    one_line_exit_2(
        CliRunner().invoke(adsmon, ["analyze", str(SAMPLE), "--report", "newdir/"]), "is a folder"
    )
    assert leftovers(tmp_path) == ["existing"]  # no file named newdir


def test_the_fleet_report_folder_must_not_be_a_file(tmp_path):
    existing = tmp_path / "reports"
    existing.write_text("keep me")
    result = CliRunner().invoke(adsmon, ["analyze", str(ROOT / "logs"), "--report", str(existing)])
    one_line_exit_2(result, "--report", "is a file")
    assert existing.read_text() == "keep me"


def test_outputs_appear_whole_with_their_folder_and_no_temporary_file(tmp_path):
    out = tmp_path / "new" / "deeper"
    result = CliRunner().invoke(
        adsmon,
        [
            "analyze",
            str(SAMPLE),
            "--report",
            str(out / "r.json"),
            "--csv",
            str(out / "c.csv"),
            "--save",
            str(out / "s.rrd"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert leftovers(out) == ["c.csv", "r.json", "s.rrd"]
    assert json.loads((out / "r.json").read_text())["source"] == str(SAMPLE)
    assert (out / "c.csv").read_text().startswith("t_s,")
    assert (out / "s.rrd").stat().st_size > 100_000


def test_a_bad_input_after_the_outputs_were_reserved_leaves_nothing(tmp_path):
    out = tmp_path / "made"
    result = CliRunner().invoke(
        adsmon, ["analyze", str(tmp_path / "missing.tlog"), "--report", str(out / "r.json")]
    )
    one_line_exit_2(result, "no such file")
    assert leftovers(tmp_path) == []  # the folder made for the report is gone too


def test_simulate_and_corrupt_check_their_output_first(tmp_path):
    sim = CliRunner().invoke(fault_injector, ["simulate", "--seconds", "5", "--out", "/proc/x.tlog"])
    one_line_exit_2(sim, "--out /proc/x.tlog", "cannot write there")
    bad = CliRunner().invoke(fault_injector, ["corrupt", str(SAMPLE), "/proc/y.tlog"])
    one_line_exit_2(bad, "/proc/y.tlog", "cannot write there")
    good = CliRunner().invoke(
        fault_injector, ["corrupt", str(SAMPLE), str(tmp_path / "c.tlog"), "--scenario", "table1-3"]
    )
    assert good.exit_code == 0, good.output
    assert leftovers(tmp_path) == ["c.faults.json", "c.tlog"]


# -- nonsense accepted ------------------------------------------------------------------------
def scenario_file(tmp_path, **fault):
    entry = {"variable": "alpha", "probe": 1, "type": "bias", "t_start": 120.0, "amplitude": 0.01, **fault}
    body = "[[fault]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in entry.items())
    path = tmp_path / "scenario.toml"
    path.write_text(body)
    return str(path)


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        ({"probe": 7}, ["probe 7", "3 alpha probes"]),
        ({"type": "oscillation", "amplitude": -0.03}, ["amplitude -0.03", "negative"]),
        ({"t_start": 5000.0}, ["5000.00 s", "outside the log"]),
        ({"t_start": 30.0}, ["30.00 s", "own clock"]),
        ({"t_start": "soon"}, ["t_start", "number"]),
    ],
)
def test_a_scenario_the_log_cannot_carry_is_refused(tmp_path, fault, words):
    result = CliRunner().invoke(
        adsmon, ["analyze", str(SAMPLE), "--faults", scenario_file(tmp_path, **fault), "--json"]
    )
    one_line_exit_2(result, *words)


def test_a_fault_onset_outside_the_log_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a refusal that regressed writes x.tlog here, not in the checkout
    negative = CliRunner().invoke(
        adsmon, ["analyze", str(SAMPLE), "--inject", "perpignan", "--fault-at", "-50"]
    )
    one_line_exit_2(negative, "--fault-at")
    late = CliRunner().invoke(adsmon, ["analyze", str(SAMPLE), "--inject", "perpignan", "--fault-at", "500"])
    one_line_exit_2(late, "outside the log")
    sim = CliRunner().invoke(
        fault_injector, ["simulate", "--seconds", "10", "--fault-at", "20", "--out", "x.tlog"]
    )
    one_line_exit_2(sim, "--fault-at 20", "past the end")


def test_corrupting_a_variable_the_log_lacks_is_refused(shared_logs, tmp_path):
    pitot_only = shared_logs / "alfa_2018-07-30-17-36-35.tlog"
    result = CliRunner().invoke(
        fault_injector, ["corrupt", str(pitot_only), str(tmp_path / "o.tlog"), "--scenario", "perpignan"]
    )
    one_line_exit_2(result, "no alpha probe")
    assert leftovers(tmp_path) == []  # no manifest of faults never applied


def test_an_empty_folder_is_an_error_not_an_empty_table(tmp_path):
    one_line_exit_2(CliRunner().invoke(adsmon, ["analyze", str(tmp_path)]), "no logs in this folder")


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"gap_s": "fast"}, "'gap_s': 'fast' must be a number"),
        ({"gust_sigma": 5}, "'gust_sigma': 5 must be a list of 3 numbers"),
        ({"alpha": {"window": 100000000}}, "'alpha.window'"),
        ({"alpha": {"window": "long"}}, "'alpha.window'"),
        ({"wind_sigma_m_s": -1.0}, "'wind_sigma_m_s'"),
        ({"ground_velocity_sigma_m_s": 0.0}, "'ground_velocity_sigma_m_s'"),
        ({"wind_initial_sigma_m_s": -3.0}, "'wind_initial_sigma_m_s'"),
        ({"default_altitude_m": 1e9}, "'default_altitude_m'"),
        ({"accel_sigma_m_s2": True}, "'accel_sigma_m_s2'"),
    ],
)
def test_config_values_of_the_wrong_type_or_range_name_their_key(tmp_path, table, key):
    with pytest.raises(ConfigError, match=key.replace("(", r"\(")):
        config_from_mapping(table)
    path = tmp_path / "tuning.toml"
    lines = []
    for k, v in table.items():
        if isinstance(v, dict):
            lines += [f"[{k}]"] + [f"{sk} = {json.dumps(sv)}" for sk, sv in v.items()]
        else:
            lines.insert(0, f"{k} = {json.dumps(v) if not isinstance(v, bool) else str(v).lower()}")
    path.write_text("\n".join(lines) + "\n")
    one_line_exit_2(CliRunner().invoke(adsmon, ["analyze", str(SAMPLE), "--config", str(path)]), str(path))


def test_simulate_lengths_and_rates_are_checked_by_option(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a refusal that regressed writes x.tlog here, not in the checkout
    one_line_exit_2(
        CliRunner().invoke(fault_injector, ["simulate", "--seconds", "-5", "--out", "x.tlog"]), "--seconds"
    )
    one_line_exit_2(
        CliRunner().invoke(fault_injector, ["simulate", "--air-rate", "0", "--out", "x.tlog"]), "--air-rate"
    )


@pytest.mark.parametrize(
    ("connection", "words"),
    [
        ("bogus:xyz", ["unknown link type 'bogus'"]),
        ("udpin:0.0.0.0:port", ["port 'port'"]),
        ("tcp:1", ["HOST:PORT"]),
    ],
)
def test_a_bad_connection_string_is_named_once(connection, words):
    result = CliRunner().invoke(adsmon, ["run", connection, "--seconds", "1"])
    out = one_line_exit_2(result, connection, *words)
    assert "invalid literal" not in out


def test_evaluate_names_unknown_choices():
    one_line_exit_2(CliRunner().invoke(adsmon, ["evaluate", "--scenario", "nope"]), "--scenario nope")
    one_line_exit_2(CliRunner().invoke(adsmon, ["evaluate", "--method", "vote"]), "--method vote")
    one_line_exit_2(CliRunner().invoke(adsmon, ["evaluate", "--aircraft", "A380"]), "--aircraft A380")


def test_a_value_error_inside_the_fleet_is_a_bug_not_a_bad_log():
    """A ValueError from the library (here: an injection of 0 probes) must not pass for bad input."""
    with pytest.raises(ValueError, match="n_probes"):
        analyze_many([SAMPLE], injection=Injection("none", probes=0), workers=1)
