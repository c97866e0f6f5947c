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

from multinet.evaluate import constant_losses
from multinet.train import TrainConfig, train


def constant_loss(config: TrainConfig) -> dict[str, float]:
    """Per mode: the validation loss of predicting that mode's training-split mean."""
    return constant_losses([Path(r) for r in config.runs], config.moments, config.mode_names)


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
