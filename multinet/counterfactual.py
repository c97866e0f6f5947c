"""Counterfactual modes: what a model would do at a moment under every behavioral mode it knows.

MultiNet's idea is that the behavioral mode is an input, so at any moment one can ask what the
network would have done in another mode, and whether it listens to the mode at all. This module
answers both on the one prediction path and the one trajectory model:

- predictions: the same moment's images are fed once per mode the model knows, through the one
  `Predictor` call (`multinet.checkpoints.Predictor`), so a MultiNet gets each one-hot, a
  branched net each head, and an MTL group each mode's own network (the Predictor routes a row
  to its mode's member). A whole run goes through `multinet.predict.predict_batches`, whose
  moments are built once per frame whatever the number of modes.
- mode sensitivity of a moment: how far apart the modes' predicted paths are at the 10th step,
  in metres on the ground (`multinet.trajectory.predict_paths`, the bicycle every view draws),
  per pair of modes and the largest of the pairs.
- per run: the median per pair, and the fraction of moments where the mode "changes nothing"
  (the largest pair under `NO_DIFFERENCE_M`).

A model whose mode input has no effect (its mode channels' weights are zero) gives the same
outputs for every mode bit for bit, the same paths, and a sensitivity of exactly 0.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from multinet.moments import N_STEPS
from multinet.predict import OUTPUTS, Predict, finite_or_none, predict_batches, split_prediction
from multinet.trajectory import RunGeometry, predict_paths

# Two modes whose 10th-step positions are closer than this "change nothing". 2.5 cm is a tenth
# of the model car's width (CarParams.width_m, 0.25 m) and about the width of the line a path
# is drawn with on the 168-pixel camera image at the 10th step (one pixel covers about 1.2 cm
# one metre ahead): paths closer than that are drawn on top of each other, and a car that ends
# 2.5 cm to one side has, for any purpose of driving, gone the same way.
NO_DIFFERENCE_M = 0.025
STEP = N_STEPS  # the step sensitivity is measured at: the 10th, as the paper's error


class CounterfactualError(ValueError):
    """Counterfactuals cannot be made (no modes, or arrays of the wrong shape)."""


def mode_pairs(modes: Sequence[str]) -> list[tuple[str, str]]:
    """Every unordered pair of modes, in the model's mode order: (direct, follow), ..."""
    return list(itertools.combinations(modes, 2))


def pair_name(pair: tuple[str, str]) -> str:
    """A pair as a key of the API's and the CSV's columns: 'direct-follow'."""
    return f"{pair[0]}-{pair[1]}"


# ---- predictions under every mode ---------------------------------------------------------


def all_modes(predict: Predict, n_modes: int) -> Predict:
    """A predict function giving (B, M * 20): the 20 outputs under mode 0, then 1, ...

    It ignores the modes it is given; each mode is one call of `predict` over the whole batch,
    so the batch (and each network's arithmetic) is the same for every mode.
    """
    if n_modes < 1:
        raise CounterfactualError("a model knows at least one mode")

    def predict_all(images: torch.Tensor, _modes: torch.Tensor) -> torch.Tensor:
        b = images.shape[0]
        return torch.cat([predict(images, torch.full((b,), m, dtype=torch.int64))
                          for m in range(n_modes)], dim=1)  # (B, M * 20)

    return predict_all


def predict_modes(predict: Predict, images: torch.Tensor, n_modes: int) -> np.ndarray:
    """(B, 12, 94, 168) images -> (B, M, 20) float32: each moment's outputs under every mode."""
    out = all_modes(predict, n_modes)(images, torch.zeros(images.shape[0], dtype=torch.int64))
    return out.detach().float().cpu().numpy().reshape(images.shape[0], n_modes, OUTPUTS)


def predict_run_modes(predict: Predict, run_path: Path, n_frames: int, n_modes: int,
                      batch: int = 64, progress: Callable[[float], None] | None = None
                      ) -> np.ndarray:
    """(N, M, 20) float32 predictions of every frame of a run under each of the model's modes.

    Moments are built once per frame (`predict_batches`); the network runs once per mode.
    """
    out = np.empty((n_frames, n_modes, OUTPUTS), np.float32)
    unused = np.zeros(n_frames, dtype=np.int64)  # all_modes sets each mode itself
    for start, stop, values in predict_batches(all_modes(predict, n_modes), run_path, unused,
                                               batch):
        out[start:stop] = values.reshape(stop - start, n_modes, OUTPUTS)
        if progress is not None:
            progress(stop / n_frames)
    return out


def model_run_sensitivity(info: object, run_path: Path, modes: Sequence[str], stride: int,
                          batch: int = 64, device: str = "cpu") -> ModeSensitivity:
    """One model's sensitivity on one run, from the model's file: a unit a remote worker
    (viewer/cluster.py) runs with nothing but the run's and the checkpoint's paths."""
    from multinet.checkpoints import load_predictor
    from multinet.runs import Run
    from multinet.trajectory import run_geometry

    with Run(run_path) as r:
        n, geometry = len(r), run_geometry(r, stride)
    values = predict_run_modes(load_predictor(info, device), run_path, n, len(modes), batch)
    return run_sensitivity(values, modes, geometry)


# ---- paths and sensitivity ------------------------------------------------------------------


def mode_paths(values: np.ndarray, geometry: RunGeometry) -> np.ndarray:
    """(N, M, 20) outputs -> (N, M, 11, 2) paths on the ground, car frame, metres.

    `geometry` is the run's car with the model's stride (`run_geometry(run, stride)`).
    """
    values = np.asarray(values)
    if values.ndim != 3 or values.shape[2] != OUTPUTS:
        raise CounterfactualError(f"values must be (N, M, {OUTPUTS}), got {values.shape}")
    n, m, _ = values.shape
    steer, motor = split_prediction(values.reshape(n * m, OUTPUTS))  # (N*M, 10) each
    paths = predict_paths(steer, motor, car=geometry.car, dt=geometry.dt)  # (N*M, 11, 2)
    return paths.reshape(n, m, N_STEPS + 1, 2)


@dataclass(frozen=True)
class ModeSensitivity:
    """How far apart a model's modes take the car at the 10th step, at every frame of a run."""

    modes: tuple[str, ...]  # the model's own mode order
    pairs: tuple[tuple[str, str], ...]  # mode_pairs(modes)
    pair_m: np.ndarray  # (N, P) metres between the pair's 10th-step positions
    max_m: np.ndarray  # (N,) the largest of the pairs; 0 for a model with one mode

    @property
    def frames(self) -> int:
        return len(self.max_m)

    def changes_nothing(self, threshold: float = NO_DIFFERENCE_M) -> np.ndarray:
        """(N,) bool: no two modes end the 10th step `threshold` metres apart or more."""
        return self.max_m < threshold


def sensitivity(paths: np.ndarray, modes: Sequence[str]) -> ModeSensitivity:
    """(N, M, 11, 2) mode paths -> distances at the 10th step, per pair and the largest."""
    paths = np.asarray(paths, dtype=np.float64)
    modes = tuple(modes)
    if paths.ndim != 4 or paths.shape[1] != len(modes) or paths.shape[3] != 2:
        raise CounterfactualError(f"paths must be (N, {len(modes)}, K, 2), got {paths.shape}")
    end = paths[:, :, STEP, :]  # (N, M, 2): where each mode has the car after 10 steps
    index = list(itertools.combinations(range(len(modes)), 2))
    pair_m = np.zeros((len(paths), len(index)))
    for p, (i, j) in enumerate(index):
        pair_m[:, p] = np.hypot(*(end[:, i] - end[:, j]).T)  # (N,)
    max_m = pair_m.max(axis=1) if index else np.zeros(len(paths))
    return ModeSensitivity(modes, tuple(mode_pairs(modes)), pair_m, max_m)


def run_sensitivity(values: np.ndarray, modes: Sequence[str],
                    geometry: RunGeometry) -> ModeSensitivity:
    """(N, M, 20) counterfactual predictions of a run -> its mode sensitivity per frame."""
    return sensitivity(mode_paths(values, geometry), modes)


def scored_frames(n: int) -> np.ndarray:
    """The frames a run's summary counts: every one but frame 0, whose t-1 image is a stand-in
    (frame 0 itself). Every other frame is a moment the model could be asked to drive."""
    return np.arange(1, n)


def summary(sens: ModeSensitivity, frames: np.ndarray | None = None,
            threshold: float = NO_DIFFERENCE_M) -> dict:
    """A run's numbers: moments counted, median metres per pair and of the largest pair, the
    fraction where the mode changes nothing (no pair `threshold` apart) and per pair (those two
    modes end under `threshold` apart), and whether the model ignores the mode (the largest
    pair is exactly 0 at every counted moment)."""
    frames = scored_frames(sens.frames) if frames is None else np.asarray(frames, np.int64)
    pair_m, max_m = sens.pair_m[frames], sens.max_m[frames]
    n = int(len(frames))
    return {
        "modes": list(sens.modes),
        "moments": n,
        "threshold_m": threshold,
        "median_m": {pair_name(p): _median(pair_m[:, i]) for i, p in enumerate(sens.pairs)},
        "median_max_m": _median(max_m),
        "changes_nothing": float(np.mean(max_m < threshold)) if n else None,
        "changes_nothing_pair": {pair_name(p): float(np.mean(pair_m[:, i] < threshold))
                                 if n else None for i, p in enumerate(sens.pairs)},
        "ignores_mode": bool(n and np.all(max_m == 0.0)),
    }


def model_summary(parts: Sequence[ModeSensitivity],
                  threshold: float = NO_DIFFERENCE_M) -> dict:
    """One model's numbers over several runs: `summary` of every run's counted moments pooled
    (a run of 9,000 frames weighs ten times one of 900)."""
    if not parts:
        raise CounterfactualError("no runs to summarize")
    if len({p.modes for p in parts}) != 1:
        raise CounterfactualError("the runs' sensitivities are of different modes")
    counted = [scored_frames(p.frames) for p in parts]
    pooled = ModeSensitivity(parts[0].modes, parts[0].pairs,
                             np.concatenate([p.pair_m[f] for p, f in zip(parts, counted,
                                                                         strict=True)]),
                             np.concatenate([p.max_m[f] for p, f in zip(parts, counted,
                                                                        strict=True)]))
    return summary(pooled, np.arange(pooled.frames), threshold)


def _median(values: np.ndarray) -> float | None:
    return finite_or_none(float(np.median(values))) if len(values) else None


__all__ = [
    "NO_DIFFERENCE_M",
    "STEP",
    "CounterfactualError",
    "ModeSensitivity",
    "all_modes",
    "mode_pairs",
    "model_summary",
    "mode_paths",
    "pair_name",
    "predict_modes",
    "predict_run_modes",
    "run_sensitivity",
    "scored_frames",
    "sensitivity",
    "summary",
]
