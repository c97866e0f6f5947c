"""`multinet-view sample`: a workspace with every mode, conditions, and corrections."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multinet.modes import OperationMode
from multinet.runs import Run, list_runs
from multinet.validate import validate
from viewer.cli import main


def test_sample_makes_a_valid_workspace_and_refuses_to_overwrite(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ws"
    assert main(["sample", "--out", str(out), "--minutes", "0.25", "--seed", "1"]) == 0
    runs = list_runs(out / "runs")
    assert len(runs) == 7
    modes, conditions, operations = set(), set(), set()
    for path in runs:
        assert validate(path) == [], path
        with Run(path) as r:
            modes |= set(np.unique(r.behavioral).tolist())
            operations |= set(np.unique(r.operation).tolist())
            conditions.add(r.attrs["condition"])
    assert modes == {0, 1, 2}
    assert {"day", "night", "evening"} <= conditions and len(conditions) >= 5
    assert OperationMode.AUTONOMOUS in operations
    capsys.readouterr()
    assert main(["sample", "--out", str(out), "--minutes", "0.25"]) == 2
    assert "--force" in capsys.readouterr().err
