"""The README's commands stay true: the test command is what CI runs; every command is documented."""

from __future__ import annotations

import re

from click.testing import CliRunner

from adsmon.cli import main as adsmon_main
from fault_injector.cli import main as injector_main

from .conftest import ROOT


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```\n(python3 -m venv .*?)\n```", quick)


def test_quick_start_has_two_commands_and_ci_runs_the_test_one():
    commands = readme_commands()
    assert len(commands) == 2
    assert commands[1] in (ROOT / ".ci" / "run").read_text()
    assert "pytest" in commands[1]


def test_every_command_has_help_with_an_example():
    runner = CliRunner()
    for group in (adsmon_main, injector_main):
        for name in group.commands:
            result = runner.invoke(group, [name, "--help"])
            assert result.exit_code == 0, name
            assert "Example" in result.output, f"{name} --help has no example"
