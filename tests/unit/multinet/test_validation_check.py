"""An experiment refuses a split without validation moments for a mode it trains (issue 13,
part 5): the loss would be NaN, printed as `-`, and it would exit 0 having compared nothing.
A plain training still runs, its validation loss `-`, so a small workspace can train."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from multinet.experiment import ExperimentConfig, run_experiment
from multinet.moments import MomentConfig
from multinet.runs import RunWriter
from multinet.sampling import validation_frames
from multinet.train import TrainConfig, TrainError, check_validation, train
from tests.integration.conftest import frame_image


def _config(runs: list[Path], tmp_path: Path, **moments: object) -> TrainConfig:
    return TrainConfig(runs=tuple(str(r) for r in runs), models_dir=str(tmp_path / "models"),
                       epochs=1, batch_size=6, moments_per_epoch=12, threads=1, seed=0,
                       moments=MomentConfig(**moments))  # type: ignore[arg-type]


def _run_with_furtive_only_in_training(path: Path) -> Path:
    """120 frames in four 30-frame segments, furtive only in one the split keeps for training."""
    val = validation_frames("fixed-run", 120, segment_frames=30, val_fraction=0.5, seed=0)
    train_segment = int(np.flatnonzero(~val)[0]) // 30
    behavioral = np.arange(120) // 10 % 2  # direct and follow everywhere
    behavioral[train_segment * 30:(train_segment + 1) * 30] = 2
    with RunWriter(path, run_id="fixed-run", source="test") as w:
        for i in range(120):
            w.append(frame_image(i, 0), frame_image(i, 1), timestamp=i / 30.0,
                     steer=0.5 + 0.3 * np.sin(i / 10), motor=0.6,
                     behavioral=int(behavioral[i]), operation=0)
    return path


def test_a_mode_only_in_training_segments_is_named(tmp_path: Path) -> None:
    run = _run_with_furtive_only_in_training(tmp_path / "a.h5")
    config = _config([run], tmp_path, segment_frames=30, val_fraction=0.5)
    with pytest.raises(TrainError, match=r"no validation moments for mode furtive: the split "
                                         r"holds out 50% of each run in contiguous 30-frame"):
        check_validation(config)
    last = train(config).history[-1]  # a plain training runs; furtive has no validation loss
    assert last["val_loss_per_mode"]["furtive"] is None
    assert last["val_loss_per_mode"]["direct"] is not None


def test_an_experiment_checks_before_its_first_trial(tmp_path: Path) -> None:
    run = _run_with_furtive_only_in_training(tmp_path / "a.h5")
    config = ExperimentConfig(out_dir=str(tmp_path / "out"), trials=2, train=_config(
        [run], tmp_path, segment_frames=30, val_fraction=0.5))
    events: list[dict] = []
    with pytest.raises(TrainError, match="no validation moments for mode furtive"):
        run_experiment(config, events.append)
    assert events == [] and not (tmp_path / "out").exists()


def test_no_validation_at_all_says_any_mode(make_run: Callable[..., Path],
                                            tmp_path: Path) -> None:
    run = make_run(n=120)  # one 300-frame segment at most: 10% of it is no segment
    with pytest.raises(TrainError, match="no validation moments for any mode"):
        check_validation(_config([run], tmp_path))


def test_val_fraction_zero_trains_without_validation(make_run: Callable[..., Path],
                                                     tmp_path: Path) -> None:
    result = train(_config([make_run(n=120)], tmp_path, val_fraction=0.0))
    assert result.history[-1]["val_loss"] is None


def test_an_experiment_refuses_val_fraction_zero(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--val-fraction must be > 0"):
        ExperimentConfig(out_dir=str(tmp_path), train=TrainConfig(
            save=False, moments=MomentConfig(val_fraction=0.0)))


def test_the_experiment_cli_exits_2_with_the_line(make_run: Callable[..., Path],
                                                  tmp_path: Path) -> None:
    runs = tmp_path / "ws" / "runs"
    runs.mkdir(parents=True)
    make_run(n=120, name="a.h5", folder=runs, encoding="jpeg")
    out = subprocess.run([sys.executable, "-m", "viewer.cli", "experiment", str(runs.parent),
                          "--trials", "2", "--epochs", "1", "--batch-size", "6", "--threads", "1"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith(
        "multinet-view experiment: no validation moments for any mode")
    assert "Traceback" not in out.stderr
    assert not (runs.parent / "results" / "experiment" / "experiment.json").exists()
