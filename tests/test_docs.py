"""The README stays true: two quick-start commands, the test one is what CI runs, every command is
documented there and has --help with an example."""

from __future__ import annotations

import re
import subprocess
import sys

from click.testing import CliRunner

from adsmon.cli import main as adsmon_main
from fault_injector.cli import main as injector_main

from .conftest import ROOT

README = (ROOT / "README.md").read_text()


def readme_commands() -> list[str]:
    quick = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```\n(python3 -m venv .*?)\n```", quick)


def test_quick_start_has_two_commands_and_ci_runs_the_test_one():
    commands = readme_commands()
    assert len(commands) == 2
    assert commands[1] in (ROOT / ".ci" / "run").read_text()
    assert "pytest" in commands[1]
    assert "logs/" in commands[0]  # the main job on a shipped sample


def test_the_quick_start_job_prints_what_the_readme_shows(tmp_path):
    job = readme_commands()[0].split("&& .venv/bin/", 2)[-1].split()
    assert job[:2] == ["adsmon", "analyze"]
    args = [a if not a.endswith((".rrd", ".json")) else str(tmp_path / a) for a in job[1:]]
    result = CliRunner().invoke(adsmon_main, args)
    assert result.exit_code == 0, result.output
    shown = README.split("What the first command prints:", 1)[1].split("```")[1].strip()
    assert result.output.strip() == shown


def commands(prog, group, words=()):
    """Every command as (words after the program, its group), subcommands of groups too."""
    for name, command in group.commands.items():
        yield (*words, name), group
        if hasattr(command, "commands"):
            yield from commands(prog, command, (*words, name))


def test_every_command_is_documented_with_help_and_an_example():
    runner = CliRunner()
    for prog, group in (("adsmon", adsmon_main), ("fault-injector", injector_main)):
        for words, _ in commands(prog, group):
            assert f"`{prog} {' '.join(words)}" in README, f"{prog} {' '.join(words)} is not in the README"
            result = runner.invoke(group, [*words, "--help"])
            assert result.exit_code == 0, words
            assert "Example" in result.output, f"{' '.join(words)} --help has no example"


def test_python_dash_m_works():
    for module in ("adsmon", "fault_injector"):
        done = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True)
        assert done.returncode == 0 and "Usage" in done.stdout


def test_first_use_help_texts_say_the_right_thing():
    runner = CliRunner()
    for group in (adsmon_main, injector_main):
        top = runner.invoke(group, ["--help"])
        assert top.exit_code == 0 and "Examples:" in top.output
    listing = runner.invoke(adsmon_main, ["--help"]).output
    assert "Fig." not in listing and "Figure 3" in listing  # click cut the short help at "Fig."
    run_help = runner.invoke(adsmon_main, ["run", "--help"]).output
    assert "several logs" not in run_help
    proxy_help = " ".join(runner.invoke(injector_main, ["proxy", "--help"]).output.split())
    assert proxy_help.count("default: 60 s") == 1 and "third of the way" not in proxy_help


def test_without_jsbsim_evaluate_and_simulate_say_so_in_one_line(monkeypatch, tmp_path):
    import sys

    monkeypatch.setitem(sys.modules, "jsbsim", None)  # as if the sim extra were not installed
    runner = CliRunner()
    evaluate = runner.invoke(adsmon_main, ["evaluate", "--quick"])
    simulate = runner.invoke(injector_main, ["simulate", "--out", str(tmp_path / "x.tlog")])
    for result in (evaluate, simulate):
        assert result.exit_code == 2 and "pip install 'adsmon[sim]'" in result.output
        assert len(result.output.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
