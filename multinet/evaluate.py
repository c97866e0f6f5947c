"""Evaluation: the paper's validation loss per behavioral mode, trial statistics, ΔLoss%.

Validation loss is the MSE of the 10th steer and the 10th motor value only (outputs 9 and 19):
the furthest prediction, the one that shows whether the net anticipates. Training loss is the
MSE over all 20 outputs. Across trials (different seeds) we report the mean and a 95% confidence
interval from Student's t distribution, and ΔLoss% = (MTL - MultiNet) / MultiNet x 100, so a
positive ΔLoss% means MultiNet's loss is lower. The validation loss itself is written once, in
`multinet.predict` (`squared_errors`, `ModeLosses`): the trainer, this module, experiments, the
server's `/scores` and the review queue all sum it there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from scipy import stats

from multinet.checkpoints import ModelInfo, load_predictor
from multinet.moments import MomentConfig, MomentDataset
from multinet.predict import (  # noqa: F401 - delta_loss_percent, the 10th's indices: evaluate's
    MOTOR_10,
    STEER_10,
    ModeLosses,
    ModeMap,
    delta_loss_percent,
    moment_config,
    squared_errors,
)


def train_loss(outputs: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """MSE over all 20 outputs: (B, 20), (B, 20) -> scalar."""
    return torch.nn.functional.mse_loss(outputs, targets)


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and the two-sided t-distribution confidence interval: (mean, low, high).

    half-width = t_{(1+c)/2, n-1} x s / sqrt(n), with s the sample standard deviation (ddof=1).
    With one value the interval is undefined and returned as (mean, nan, nan); None and nan
    values (a mode with no validation moments) are left out.
    """
    x = np.asarray([v for v in values if v is not None and not math.isnan(v)], dtype=np.float64)
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    mean = float(x.mean())
    if x.size < 2:
        return (mean, math.nan, math.nan)
    half = float(stats.t.ppf((1 + confidence) / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return (mean, mean - half, mean + half)


def curve_ci(curves: Sequence[Sequence[float]], confidence: float = 0.95) -> dict[str, list]:
    """Per-epoch mean and CI over trials: curves (trials, epochs) -> {"mean","low","high","n"}."""
    arr = np.asarray([[math.nan if v is None else v for v in c] for c in curves],
                     dtype=np.float64)  # (T, E); None (a mode with no moments) -> nan, skipped
    cols = [mean_ci(arr[:, e].tolist(), confidence) for e in range(arr.shape[1])]
    return {
        "mean": [c[0] for c in cols],
        "low": [c[1] for c in cols],
        "high": [c[2] for c in cols],
        "n": int(arr.shape[0]),
    }


def intervals_overlap(a: tuple[float, float, float], b: tuple[float, float, float]) -> bool | None:
    """Whether two (mean, low, high) intervals overlap; None when either is undefined."""
    if any(math.isnan(v) for v in (a[1], a[2], b[1], b[2])):
        return None
    return a[1] <= b[2] and b[1] <= a[2]


def evaluate_model(info: ModelInfo, runs: Sequence[Path], *, moments: MomentConfig | None = None,
                   batch_size: int = 256, device: str = "cpu") -> dict:
    """Validation loss per mode and overall of a saved model on the validation split of runs.

    The split is the one the model was trained with (its checkpoint's moment settings) unless
    `moments` is given; the result names the split's fingerprint, so comparisons can be checked.
    Moments of modes the model was not trained on are left out. The errors and their sums are
    `multinet.predict`'s, the same code that scores a run for the viewer's Compare tab.
    """
    moments = moments or moment_config(info.meta)
    dataset = MomentDataset(list(runs), moments, split="val")
    predictor = load_predictor(info, device)
    mode_map = ModeMap(info.modes, info.name)
    used = np.flatnonzero(mode_map.known(dataset.behavioral))
    losses = ModeLosses(tuple(info.modes))
    for i in range(0, len(used), batch_size):
        batch = dataset.batch(used[i:i + batch_size])
        own = mode_map(batch["mode_index"])  # (B,) the model's own mode order
        losses.add(squared_errors(predictor(batch["images"], own), batch["targets"]), own.numpy())
    scores = losses.validation()
    constant = {m: (c if math.isfinite(c) else None)  # JSON has no NaN
                for m, c in constant_losses(list(runs), moments, info.modes,
                                            val_ds=dataset).items()}
    ratio = {m: (v / constant[m] if v is not None and constant.get(m) else None)
             for m, v in scores["val_loss_per_mode"].items()}
    return {"name": info.name, "kind": info.kind, "epoch": info.meta.get("epoch"),
            "split_fingerprint": dataset.fingerprint(), **scores,
            "constant_per_mode": constant, "ratio_per_mode": ratio}


def constant_losses(runs: Sequence[Path], moments: MomentConfig, mode_names: Sequence[str],
                    val_ds: MomentDataset | None = None) -> dict[str, float]:
    """Per mode: the validation loss of predicting that mode's training-split mean, the trivial
    baseline a model must beat (issue 23 aims at half of it). NaN where a split has none of
    the mode's moments. `val_ds`: the validation split of the same runs and moments when the
    caller holds it already (evaluate_model), so it is not indexed twice."""
    mode_map = ModeMap(tuple(mode_names))
    train_ds = MomentDataset(list(runs), moments, split="train")
    val_ds = val_ds if val_ds is not None else MomentDataset(list(runs), moments, split="val")
    train_modes = mode_map(np.asarray(train_ds.behavioral))  # -1: a mode the model lacks
    val_modes = mode_map(np.asarray(val_ds.behavioral))
    out: dict[str, float] = {}
    for i, name in enumerate(mode_names):
        tr, va = np.flatnonzero(train_modes == i), np.flatnonzero(val_modes == i)
        if not tr.size or not va.size:
            out[name] = float("nan")
            continue
        mean = torch.from_numpy(train_ds.targets(tr.tolist()).mean(0))  # (20,)
        truth = torch.from_numpy(val_ds.targets(va.tolist()))  # (n, 20)
        out[name] = float(squared_errors(mean.expand_as(truth), truth).mean())
    return out
