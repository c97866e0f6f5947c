"""One rule for the shortest run (multinet.runs.MIN_RUN_FRAMES), shared by curate, export and
import: curate does not cut what no importer takes back, and no export writes it."""

from __future__ import annotations

from pathlib import Path

import pytest

from multinet.runs import MIN_RUN_FRAMES, Run, RunWriter
from tests.conftest import known_frame
from viewer.cli import main


def _run(path: Path, n: int) -> Path:
    with RunWriter(path, source="sim") as w:
        for i in range(n):
            w.append(known_frame(i, 0), known_frame(i, 1), timestamp=i / 30, steer=0.5,
                     motor=0.5, behavioral=0, operation=0)
    return path


def _one_line(capsys, argv: list[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip() and "%|" not in ln]
    assert len(err) == 1, err
    return err[0]


def test_curate_refuses_a_cut_shorter_than_a_run(tmp_path: Path, capsys) -> None:
    src = _run(tmp_path / "runs" / "drive.h5", 10)
    line = _one_line(capsys, ["curate", str(src), "--keep", "3:4", "--out", "cut"])
    assert f"1 frame(s); a run needs at least {MIN_RUN_FRAMES}" in line, line
    assert not (tmp_path / "runs" / "cut.h5").exists()
    assert main(["curate", str(src), "--keep", "3:5", "--out", "cut"]) == 0
    with Run(tmp_path / "runs" / "cut.h5") as run:
        assert len(run) == MIN_RUN_FRAMES


@pytest.mark.parametrize("fmt,out", [("rrd", "x.rrd"), ("mcap", "x.mcap"),
                                     ("donkeycar", "tub"), ("lerobot", "ds")])
def test_no_export_writes_a_run_no_importer_takes_back(fmt: str, out: str, tmp_path: Path,
                                                       capsys) -> None:
    src = _run(tmp_path / "runs" / "one.h5", 1)
    line = _one_line(capsys, ["export", fmt, str(src), "--out", str(tmp_path / out)])
    assert "one.h5: 1 frame(s); a run needs at least 2; nothing to export" in line, line
    assert not (tmp_path / out).exists()
