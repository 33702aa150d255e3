"""The shipped samples are what logs/README.md says: made by the simulator, re-creatable byte for byte."""

from __future__ import annotations

import json
import shlex

from click.testing import CliRunner

from fault_injector.cli import main as cli

from .conftest import ROOT

LOGS = ROOT / "logs"


def test_every_sample_has_its_manifest_truth_and_command():
    logs = sorted(LOGS.glob("*.tlog"))
    assert len(logs) == 6
    readme = (LOGS / "README.md").read_text()
    script = (LOGS / "make_samples.sh").read_text()
    for log in logs:
        stem = log.with_suffix("")
        doc = json.loads(stem.with_suffix(".faults.json").read_text())
        assert {"seed", "range", "faults"} <= set(doc)
        assert stem.with_suffix(".truth.npz").exists()
        assert log.name in readme and log.name in script


def test_a_sample_is_recreated_byte_for_byte(tmp_path):
    doc = json.loads((LOGS / "b747_table1-2.faults.json").read_text())
    args = shlex.split(doc["command"])[1:]
    out_index = args.index("--out") + 1
    args[out_index] = str(tmp_path / "again.tlog")
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert (tmp_path / "again.tlog").read_bytes() == (LOGS / "b747_table1-2.tlog").read_bytes()
