"""Learning curves: samples seen -> validation loss / the mode's constant, per behavioral mode.

The constant is the trivial baseline every model must beat: each mode's training-split mean of
the 10th steer and the 10th motor, scored on the validation split with the one validation
loss's errors (`multinet.predict.squared_errors`). A ratio below 1 is learning; the issue
aims at 0.5. A curve is one training whose epochs are short (`moments_per_epoch` = the
samples between two points), so the trainer's per-epoch validation gives the points and a
cosine schedule spans the whole curve.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from multinet.moments import MomentDataset
from multinet.predict import ModeMap, squared_errors
from multinet.train import TrainConfig, train


def constant_loss(config: TrainConfig) -> dict[str, float]:
    """Per mode: the validation loss of predicting that mode's training-split mean."""
    runs = [Path(r) for r in config.runs]
    mode_map = ModeMap(config.mode_names)
    out: dict[str, float] = {}
    train_ds = MomentDataset(runs, config.moments, split="train")
    val_ds = MomentDataset(runs, config.moments, split="val")
    train_modes = mode_map(np.asarray(train_ds.behavioral))
    val_modes = mode_map(np.asarray(val_ds.behavioral))
    for i, name in enumerate(config.mode_names):
        tr, va = np.flatnonzero(train_modes == i), np.flatnonzero(val_modes == i)
        if not tr.size or not va.size:
            out[name] = float("nan")
            continue
        mean = torch.from_numpy(train_ds.targets(tr.tolist()).mean(0))  # (20,)
        truth = torch.from_numpy(val_ds.targets(va.tolist()))  # (n, 20)
        out[name] = float(squared_errors(mean.expand_as(truth), truth).mean())
    return out


def learning_curve(config: TrainConfig, *, samples: int, every: int) -> list[dict]:
    """Train for `samples` moments per network, validating every `every`; returns the points
    [{"samples", "val_loss_per_mode", "ratio_per_mode", "train_loss"}, ...]."""
    constant = constant_loss(config)
    cfg = replace(config, moments_per_epoch=every, epochs=max(1, samples // every), save=False)
    points = []
    for record in train(cfg).history:
        per_mode = record["val_loss_per_mode"]
        points.append({
            "samples": record["epoch"] * every, "train_loss": record["train_loss"],
            "val_loss_per_mode": per_mode,
            "ratio_per_mode": {m: (v / constant[m] if v is not None and constant[m] > 0
                                   else None) for m, v in per_mode.items()},
        })
    return points


__all__ = ["constant_loss", "learning_curve"]
