"""`multinet-view experiment`: an experiment that cannot compare anything exits 2 with one line
(no trials started, no traceback): an empty split, no recorded runs, an unknown route set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multinet.runs import RunWriter
from viewer.cli import main
from viewer.commands.experiment import PRESETS


def _run(path: Path, n: int) -> None:
    """n frames of a real run file, thirds direct / follow / furtive."""
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full((94, 168, 3), 90, np.uint8)
    with RunWriter(path, source="test") as w:
        for i in range(n):
            w.append(img, img, timestamp=i / 30, steer=0.5, motor=0.6, behavioral=i * 3 // n,
                     operation=0)


def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_an_empty_validation_split_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _run(tmp_path / "runs" / "short.h5", 90)  # one 300-frame segment: nothing held out
    err = _one_line_exit_2(["experiment", str(tmp_path), "--preset", "smoke"], capsys)
    assert "no validation moments" in err
    assert not (tmp_path / "results" / "experiment").exists()


def test_no_recorded_runs_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _run(tmp_path / "runs" / "drives" / "old" / "a-direct-r00.h5", 90)  # a drive is not data
    err = _one_line_exit_2(["experiment", str(tmp_path), "--preset", "smoke"], capsys)
    assert "no recorded runs" in err


def test_an_unknown_route_set_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _run(tmp_path / "runs" / "a.h5", 90)
    err = _one_line_exit_2(["experiment", str(tmp_path), "--route-set", "moon"], capsys)
    assert "unknown route set 'moon'" in err and "bench" in err
    err = _one_line_exit_2(["evaluate", str(tmp_path), "--drive", "--route-set", "moon",
                            "--models", "--references", "constant"], capsys)
    assert "unknown route set 'moon'" in err


def test_the_presets_scale_as_documented() -> None:
    assert PRESETS["paper"]["trials"] == 8 and PRESETS["paper"]["epochs"] == 24
    assert PRESETS["paper"]["route_set"] == "bench"
    assert PRESETS["cpu"]["route_set"] == "short" and PRESETS["smoke"]["route_set"] == "smoke"
