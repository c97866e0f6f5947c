"""`multinet-view train | experiment | evaluate` end to end on a tiny real workspace."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from multinet.checkpoints import list_models

TINY = ["--batch-size", "6", "--moments-per-epoch", "12", "--segment-frames", "30",
        "--val-fraction", "0.5", "--threads", "1"]

ONE_STEP = [*TINY[:2], "--moments-per-epoch", "6", *TINY[4:]]  # one batch an epoch


@pytest.fixture
def workspace(make_run: Callable[..., Path], tmp_path: Path) -> Path:
    ws = tmp_path / "ws"
    (ws / "runs").mkdir(parents=True)
    for r in range(2):
        i = np.arange(60)
        make_run(n=60, name=f"run{r}.h5", folder=ws / "runs", behavioral=(i // 5 + r) % 3,
                 steer=0.5 + 0.3 * np.sin(i / 7.0 + r), motor=0.55 + 0.1 * ((i // 5 + r) % 3))
    return ws


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "viewer.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_train_prints_progress_and_a_summary(workspace: Path) -> None:
    p = cli("train", str(workspace), "--kind", "mtl", "--epochs", "2", "--name", "mtl-t", *TINY)
    assert p.returncode == 0, p.stderr
    assert "12/12" in p.stderr and "step/s" in p.stderr  # the tqdm bar: 2 epochs x 3 nets x 2
    assert "epoch   2/2" in p.stdout and "saved" in p.stdout and "mtl-t-furtive" in p.stdout
    (info,) = list_models(workspace / "models")
    assert info.name == "mtl-t" and info.meta["epoch"] == 2
    again = cli("train", str(workspace), "--kind", "mtl", "--epochs", "2", "--name", "mtl-t",
                *TINY)
    assert again.returncode == 0 and "resuming" in again.stdout  # nothing left: it just reports

    ev = cli("evaluate", str(workspace), "--models", "mtl-t")
    assert ev.returncode == 0, ev.stderr
    assert "mtl-t" in ev.stdout and "furtive" in ev.stdout
    rows = list(csv.DictReader((workspace / "results" / "evaluation.csv").open()))
    assert rows[0]["model"] == "mtl-t" and float(rows[0]["overall"]) >= 0


def test_bad_input_is_one_line_and_exit_2(workspace: Path, tmp_path: Path) -> None:
    p = cli("train", str(tmp_path / "nowhere"), *TINY)
    assert p.returncode == 2 and "no such workspace" in p.stderr and "Traceback" not in p.stderr
    p = cli("train", str(workspace), "--modes", "direct,race", *TINY)
    assert p.returncode == 2 and "race" in p.stderr and "Traceback" not in p.stderr
    p = cli("evaluate", str(workspace), "--models", "ghost")
    assert p.returncode == 2 and "no models" in p.stderr


@pytest.mark.slow
def test_tiny_experiment_writes_all_its_result_files(workspace: Path) -> None:
    p = cli("experiment", str(workspace), "--trials", "2", "--epochs", "2", "--name", "tiny",
            *ONE_STEP)
    assert p.returncode == 0, p.stderr
    assert "dLoss%" in p.stdout and "parameters: MultiNet 1,691,060" in p.stdout
    out = workspace / "results" / "tiny"
    for name in ["experiment.json", "curves.csv", "trials.csv", "delta.csv", "loss_overall.png",
                 "loss_direct.png", "loss_follow.png", "loss_furtive.png"]:
        assert (out / name).stat().st_size > 0, name
    assert (out / "loss_overall.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "experiment.json").read_text())
    c = summary["curves"]["mtl"]["follow"]
    assert c["n"] == 2 and len(c["mean"]) == 2 and c["low"][1] <= c["mean"][1] <= c["high"][1]
    rows = list(csv.DictReader((out / "curves.csv").open()))
    assert len(rows) == 2 * 4 * 2  # kinds x (3 modes + overall) x epochs
    delta = summary["delta"]["mtl"]["direct"]
    mn, bl = delta["multinet"][0], delta["baseline"][0]
    assert delta["delta_loss_percent"] == pytest.approx((bl - mn) / mn * 100)
    rerun = cli("experiment", str(workspace), "--trials", "2", "--epochs", "2", "--name", "tiny",
                *ONE_STEP)
    assert rerun.returncode == 0 and "trial 0" not in rerun.stderr  # finished trials are kept
