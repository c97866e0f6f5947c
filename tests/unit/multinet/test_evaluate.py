"""The paper's losses and statistics, checked against numbers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from multinet.evaluate import (
    curve_ci,
    delta_loss_percent,
    intervals_overlap,
    mean_ci,
    train_loss,
)
from multinet.predict import ModeLosses, squared_errors


def _tiny_batch() -> tuple[torch.Tensor, torch.Tensor]:
    targets = torch.zeros(2, 20)
    outputs = torch.zeros(2, 20)
    outputs[0, 9] = 1.0  # 10th steer off by 1
    outputs[0, 19] = 3.0  # 10th motor off by 3
    outputs[1, 0] = 2.0  # 1st steer off by 2: counts for training, not validation
    outputs[1, 19] = -1.0  # 10th motor off by 1
    return outputs, targets


def test_train_loss_is_mse_over_all_20_outputs() -> None:
    outputs, targets = _tiny_batch()
    # squared errors 1 + 9 + 4 + 1 = 15 over 2 x 20 values
    assert float(train_loss(outputs, targets)) == pytest.approx(15 / 40)


def test_validation_error_uses_the_10th_steer_and_motor_only() -> None:
    outputs, targets = _tiny_batch()
    # moment 0: (1 + 9) / 2 = 5; moment 1: (0 + 1) / 2 = 0.5 (its 1st-steer error is ignored)
    assert squared_errors(outputs, targets).mean(axis=1).tolist() == pytest.approx([5.0, 0.5])


def test_validation_loss_per_mode_and_overall() -> None:
    outputs, targets = _tiny_batch()
    acc = ModeLosses(("a", "b", "c"))
    for _ in range(2):  # two batches, summed as the trainer and evaluate sum them
        acc.add(squared_errors(outputs, targets), np.array([0, 2]))
    result = acc.validation()
    assert result["val_loss_per_mode"] == {"a": 5.0, "b": None, "c": 0.5}
    assert result["val_loss"] == pytest.approx(2.75)
    assert result["val_count"] == {"a": 2, "b": 0, "c": 2}
    assert result["val_steer_per_mode"] == {"a": 1.0, "b": None, "c": 0.0}
    assert result["val_motor_per_mode"] == {"a": 9.0, "b": None, "c": 1.0}


def test_validation_overall_is_moment_weighted() -> None:
    acc = ModeLosses(("x", "y"))
    acc.add(np.full((3, 2), 1.0), np.array([0, 0, 0]))
    acc.add(np.full((1, 2), 4.0), np.array([1]))
    r = acc.validation()
    assert r["val_loss"] == pytest.approx(7 / 4)
    assert r["val_loss_per_mode"] == {"x": 1.0, "y": 4.0}


def test_mean_ci_against_a_hand_computed_case() -> None:
    # values 1, 2, 3, 4: mean 2.5, s = sqrt(5/3) = 1.29099, t(0.975, 3) = 3.182446
    # half-width = 3.182446 * 1.29099 / 2 = 2.054260
    mean, low, high = mean_ci([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5
    assert low == pytest.approx(2.5 - 2.054260, abs=1e-5)
    assert high == pytest.approx(2.5 + 2.054260, abs=1e-5)


def test_mean_ci_of_one_value_has_no_interval() -> None:
    mean, low, high = mean_ci([3.0])
    assert mean == 3.0 and math.isnan(low) and math.isnan(high)


def test_curve_ci_per_epoch() -> None:
    c = curve_ci([[1.0, 10.0], [3.0, 10.0]])
    assert c["mean"] == [2.0, 10.0]
    # two values 1 and 3: s = sqrt(2), t(0.975, 1) = 12.7062, half = 12.7062 * sqrt(2)/sqrt(2)
    assert c["high"][0] == pytest.approx(2.0 + 12.7062047, abs=1e-5)
    assert c["low"][1] == c["high"][1] == 10.0
    assert c["n"] == 2


def test_delta_loss_percent() -> None:
    assert delta_loss_percent(mtl=0.03, multinet=0.02) == pytest.approx(50.0)
    assert delta_loss_percent(mtl=0.01, multinet=0.02) == pytest.approx(-50.0)


def test_intervals_overlap() -> None:
    assert intervals_overlap((1, 0, 2), (3, 1.5, 4)) is True
    assert intervals_overlap((1, 0, 2), (5, 4, 6)) is False
    assert intervals_overlap((1, math.nan, math.nan), (5, 4, 6)) is None


def test_evaluate_reports_each_modes_constant_and_the_ratio_to_it() -> None:
    """The constant is each mode's training-split mean of the 20 outputs, scored on the
    validation split (10th steer and motor); the ratio is the model's loss over it."""
    from pathlib import Path

    from multinet.checkpoints import list_models
    from multinet.evaluate import evaluate_model
    from multinet.moments import MomentDataset
    from multinet.predict import moment_config

    sample = Path(__file__).resolve().parents[3] / "sample_data"
    runs = sorted((sample / "runs").glob("sim-0[12]-*.h5"))  # a direct and a follow run
    info = next(i for i in list_models(sample / "models") if i.name == "multinet-sample")
    result = evaluate_model(info, runs)
    config = moment_config(info.meta)
    train, val = (MomentDataset(runs, config, split=s) for s in ("train", "val"))
    for mode in ("direct", "follow"):
        index = info.modes.index(mode)
        tr = np.flatnonzero(np.asarray(train.behavioral) == index)
        va = np.flatnonzero(np.asarray(val.behavioral) == index)
        mean = train.targets(tr.tolist()).mean(0)
        truth = val.targets(va.tolist())
        want = float(np.mean((truth[:, [9, 19]] - mean[[9, 19]]) ** 2))
        assert result["constant_per_mode"][mode] == pytest.approx(want, rel=1e-5)
        assert result["ratio_per_mode"][mode] == pytest.approx(
            result["val_loss_per_mode"][mode] / want, rel=1e-5)
    assert result["constant_per_mode"]["furtive"] is None  # no furtive moments in these runs
    assert result["ratio_per_mode"]["furtive"] is None
