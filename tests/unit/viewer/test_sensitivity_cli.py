"""`multinet-view sensitivity`: real runs and real checkpoints in, the per-run CSV out."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from multinet.checkpoints import save_checkpoint
from multinet.nets import NetConfig, build_net
from tests.mode_blind import MODES, write_mode_blind
from viewer.cli import main


@pytest.fixture
def workspace(tmp_path, make_run):
    root = tmp_path / "ws"
    for sub in ("runs", "models"):
        (root / sub).mkdir(parents=True)
    make_run(n=14, folder=root / "runs", name="a.h5", encoding="jpeg")
    make_run(n=10, folder=root / "runs", name="b.h5", behavioral=np.array([1] * 10))
    write_mode_blind(root / "models", "blind")
    torch.manual_seed(0)
    save_checkpoint(root / "models" / "mn.safetensors", build_net(NetConfig()),
                    {"kind": "multinet", "modes": MODES, "epoch": 1})
    return root


def _rows(path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_mode_blind_model_table(workspace, capsys) -> None:
    assert main(["sensitivity", str(workspace), "--model", "blind"]) == 0
    out = capsys.readouterr()
    assert "blind ignores the mode" in out.out
    assert "sensitivity blind" in out.err  # the tqdm bar
    rows = _rows(workspace / "results" / "sensitivity" / "blind.csv")
    assert [r["run"] for r in rows] == ["a", "b", "all"]
    assert [r["moments"] for r in rows] == ["13", "9", "22"]  # frame 0 of each is not counted
    for r in rows:
        assert float(r["median_m_direct-follow"]) == 0.0 and float(r["median_max_m"]) == 0.0
        assert float(r["changes_nothing"]) == 1.0 and r["ignores_mode"] == "True"
    assert list(rows[0]) == ["run", "moments", "median_m_direct-follow", "median_m_direct-furtive",
                             "median_m_follow-furtive", "median_max_m", "changes_nothing",
                             "changes_nothing_direct-follow", "changes_nothing_direct-furtive",
                             "changes_nothing_follow-furtive", "ignores_mode", "threshold_m"]
    assert all(float(rows[-1][f"changes_nothing_{p}"]) == 1.0
               for p in ("direct-follow", "direct-furtive", "follow-furtive"))


def test_a_model_that_hears_the_mode_and_out(workspace, tmp_path, capsys) -> None:
    out = tmp_path / "mn.csv"
    assert main(["sensitivity", str(workspace), "--model", "mn", "--runs", "b",
                 "--out", str(out)]) == 0
    assert "ignores the mode" not in capsys.readouterr().out
    rows = _rows(out)
    assert [r["run"] for r in rows] == ["b", "all"]
    assert float(rows[0]["median_max_m"]) > 0 and rows[0]["ignores_mode"] == "False"
    assert rows[0]["median_max_m"] == rows[1]["median_max_m"]  # one run: all is that run


@pytest.mark.parametrize("argv, message", [
    (["--model", "nope"], "no model named 'nope'"),
    (["--model", "../x"], "--model"),
    (["--model", "mn", "--runs", "zzz"], "no run named 'zzz'"),
    (["--model", "mn", "--out", "x.txt"], "must be a .csv"),
    (["--model", "mn", "--batch-size", "0"], "at least 1"),
])
def test_bad_input_is_one_line_and_exit_2(workspace, capsys, argv, message) -> None:
    assert main(["sensitivity", str(workspace), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
