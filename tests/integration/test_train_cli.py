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

from multinet.checkpoints import list_models, read_meta
from viewer.commands import CommandError
from viewer.commands.train import workspace_runs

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
    rows = list(csv.DictReader((workspace / "results" / "evaluation" / "evaluation.csv").open()))
    assert rows[0]["model"] == "mtl-t" and float(rows[0]["overall"]) >= 0


def test_bad_input_is_one_line_and_exit_2(workspace: Path, tmp_path: Path) -> None:
    p = cli("train", str(tmp_path / "nowhere"), *TINY)
    assert p.returncode == 2 and "no such workspace" in p.stderr and "Traceback" not in p.stderr
    p = cli("train", str(workspace), "--modes", "direct,race", *TINY)
    assert p.returncode == 2 and "race" in p.stderr and "Traceback" not in p.stderr
    p = cli("evaluate", str(workspace), "--models", "ghost")
    assert p.returncode == 2 and "no models" in p.stderr
    p = cli("train", str(workspace), "--runs", "run0", "ghost", *TINY)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].endswith("no run named 'ghost' in "
                                                      f"{workspace / 'runs'}; runs: run0, run1")


def test_runs_are_chosen_by_their_api_names(workspace: Path) -> None:
    sub = workspace / "runs" / "dagger"
    sub.mkdir()
    (workspace / "runs" / "run1.h5").rename(sub / "r1.h5")
    runs = workspace / "runs"
    assert workspace_runs(workspace) == [runs / "dagger" / "r1.h5", runs / "run0.h5"]
    assert workspace_runs(workspace, ["dagger--r1", "run0", "dagger--r1"]) == [
        runs / "dagger" / "r1.h5", runs / "run0.h5"]
    with pytest.raises(CommandError, match="'r1'.*runs: dagger--r1, run0"):
        workspace_runs(workspace, ["r1"])


def test_a_train_job_reports_each_epochs_losses_as_result_history(workspace: Path,
                                                                 tmp_path: Path) -> None:
    """What the server's job monitor reads: the worker's JSON lines, results merged in order."""
    events = tmp_path / "events.jsonl"
    p = subprocess.run(
        [sys.executable, "-m", "viewer.job_worker", "--events", str(events), "--", "train",
         str(workspace), "--runs", "run0", "--epochs", "2", "--name", "one", "--lr", "0.25",
         *TINY], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    result: dict = {}
    seen = []
    for line in events.read_text().splitlines():
        event = json.loads(line)
        result |= event.get("result", {})
        if "history" in event.get("result", {}):
            seen.append(len(event["result"]["history"]))
    assert seen == [1, 2] and result["model"] == "one"  # one report per epoch, as it happens
    assert [r["epoch"] for r in result["history"]] == [1, 2]
    for record in result["history"]:
        assert set(record) == {"epoch", "train_loss", "val_loss", "val_loss_per_mode"}
        assert record["train_loss"] > 0 and record["val_loss"] > 0
        assert set(record["val_loss_per_mode"]) == {"direct", "follow", "furtive"}
    meta = read_meta(workspace / "models" / "one.safetensors")
    assert meta["train_config"]["lr"] == 0.25
    assert [Path(r).name for r in meta["train_config"]["runs"]] == ["run0.h5"]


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
    # the labels every trial learned from (multinet.provenance), the same for all four
    prov = summary["provenance"]
    assert [r["run"] for r in prov["runs"]] == ["run0", "run1"] and prov["trials_agree"] is True
    assert {t["provenance"]["digest"] for t in summary["trials"].values()} == {prov["digest"]}
    rerun = cli("experiment", str(workspace), "--trials", "2", "--epochs", "2", "--name", "tiny",
                *ONE_STEP)
    assert rerun.returncode == 0 and "trial 0" not in rerun.stderr  # finished trials are kept
