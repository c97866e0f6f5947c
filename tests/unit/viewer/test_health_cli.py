"""`multinet-view health WORKSPACE`: the table, --json, and one line with exit 2 on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.health_runs import SAMPLE, copy_run, flicker_run


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "viewer.cli", "health", *args],
                          capture_output=True, text=True, timeout=300)


def test_table_and_json(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    copy_run(SAMPLE / "sim-01-direct-day-expert.h5", runs / "clean.h5")
    flicker_run(runs / "planted.h5")
    (runs / "broken.h5").write_bytes(b"no run")
    p = cli(str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "flicker  frames 400-409 (furtive)" in p.stdout
    assert "broken" in p.stdout and "unreadable" in p.stdout
    assert not (tmp_path / "models").exists()  # a report writes nothing into the workspace
    j = cli(str(tmp_path), "--json")
    body = json.loads(j.stdout)
    by = {r["run"]: r for r in body["runs"]}
    assert by["clean"]["findings"] == [] and body["counts"] == {"flicker": 1}
    assert [f["start"] for f in by["planted"]["findings"]] == [400]


def test_not_a_workspace_is_one_line_and_exit_2(tmp_path: Path) -> None:
    p = cli(str(tmp_path / "nowhere"))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0 and "not a workspace" in p.stderr
