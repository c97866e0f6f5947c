"""The one prediction path: a model's predictions are made, aligned and scored here, once.

Every consumer (the server and its views, `evaluate`, the closed loop, `export-model`, the
trainer) goes through this module, so four things have one definition each:

- the mode map: a run's behavioral labels -> the model's own mode order. A model trained with
  `--modes follow,furtive` has follow at index 0; a follow frame must reach it as 0, never as
  the run's (or BehavioralMode's) index 1. A mode the model was not trained on is an error
  that names the mode and the frames, never a silent wrong one-hot.
- whole-run prediction: batched, moments built in frame order, progress reported.
- the alignment rule: prediction k (0-based) of the moment at frame t belongs to frame
  t + (k+1) * stride (`multinet.moments.target_frames`).
- the score: the paper's validation error of a moment, the squared error of the 10th steer and
  the 10th motor value, averaged; per-mode losses are the mean of it over a split's moments
  (`multinet.moments.index_run`, the same moments `MomentDataset` serves to `evaluate`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch

from multinet.modes import BEHAVIORAL_NAMES
from multinet.moment_images import MomentImages
from multinet.moments import INPUT_SHAPE, N_STEPS, MomentConfig, Split, index_run, target_frames
from multinet.runs import Run

OUTPUTS = 2 * N_STEPS  # 10 steer then 10 motor values per moment
STEER_10 = N_STEPS - 1  # output index of the 10th steer value
MOTOR_10 = 2 * N_STEPS - 1  # output index of the 10th motor value
WORST = 10  # moments listed as a model's worst
APART = 15  # frames between two listed moments, so one bad stretch is listed once

Modes = TypeVar("Modes", np.ndarray, torch.Tensor)


class PredictionError(ValueError):
    """A model cannot predict (or be scored on) a run; the message says why and what to do."""


class ModeMapError(PredictionError):
    """The run needs a behavioral mode the model was not trained on."""


# ---- the mode map ---------------------------------------------------------------------------


def behavioral_of_run(names: Sequence[str], behavioral: np.ndarray) -> np.ndarray:
    """A run's own per-frame mode indices (into its `names` attribute) -> BehavioralMode, (N,).

    Runs store indices into their own list of names; two runs may order them differently.
    """
    unknown = [n for n in names if n not in BEHAVIORAL_NAMES]
    if unknown:
        raise PredictionError(
            f"behavioral modes {unknown} are not among {', '.join(BEHAVIORAL_NAMES)}; "
            "relabel the run"
        )
    lookup = np.array([BEHAVIORAL_NAMES.index(n) for n in names], dtype=np.int64)
    own = np.asarray(behavioral, dtype=np.int64)
    if own.size and (own.min() < 0 or own.max() >= len(lookup)):
        raise PredictionError(f"behavioral index {int(own.max())} has no name in {list(names)}")
    return lookup[own]


class ModeMap:
    """BehavioralMode indices -> positions in a model's mode list (-1: the model lacks it)."""

    def __init__(self, model_modes: Sequence[str], model: str = "the model") -> None:
        unknown = [m for m in model_modes if m not in BEHAVIORAL_NAMES]
        if unknown:
            raise ModeMapError(
                f"{model} names unknown behavioral modes {unknown}; modes are "
                f"{', '.join(BEHAVIORAL_NAMES)}"
            )
        self.modes = tuple(model_modes)
        self.model = model
        self.n = len(self.modes)
        self.lookup = np.full(len(BEHAVIORAL_NAMES), -1, dtype=np.int64)
        for i, name in enumerate(self.modes):
            self.lookup[BEHAVIORAL_NAMES.index(name)] = i

    def __call__(self, behavioral: Modes) -> Modes:
        """BehavioralMode indices (numpy or torch, any shape) -> the model's indices or -1."""
        if isinstance(behavioral, torch.Tensor):
            return torch.from_numpy(self.lookup)[behavioral.to(torch.int64)]
        return self.lookup[np.asarray(behavioral, dtype=np.int64)]

    def known(self, behavioral: np.ndarray) -> np.ndarray:
        """(N,) bool: which frames have a mode the model was trained on."""
        return self(np.asarray(behavioral)) >= 0

    def require(self, behavioral: np.ndarray, where: str = "the run") -> np.ndarray:
        """The model's indices for every frame; ModeMapError naming the first mode it lacks."""
        own = self(np.asarray(behavioral))
        missing = np.flatnonzero(own < 0)
        if missing.size:
            mode = BEHAVIORAL_NAMES[int(np.asarray(behavioral)[missing[0]])]
            raise ModeMapError(
                f"{self.model} was not trained on mode {mode!r}, which {missing.size} frame(s) "
                f"of {where} need (the first is frame {int(missing[0])}); it knows "
                f"{', '.join(self.modes)}: relabel those frames or pick another model"
            )
        return own


def run_model_modes(model_modes: Sequence[str], names: Sequence[str], behavioral: np.ndarray,
                    *, model: str = "the model", where: str = "the run") -> np.ndarray:
    """A run's per-frame labels (its own indices into `names`) -> the model's indices, (N,)."""
    return ModeMap(model_modes, model).require(behavioral_of_run(names, behavioral), where)


# ---- what the model was trained with ----------------------------------------------------------


def moment_config(meta: Mapping[str, Any]) -> MomentConfig:
    """The moment settings (stride, split) a checkpoint was trained with; defaults if none.

    The split and the stride of a model's scores must be the ones it was trained on, or its
    validation moments would include training ones.
    """
    train = meta.get("train_config") if isinstance(meta, Mapping) else None
    saved = train.get("moments") if isinstance(train, Mapping) else None
    if saved is None:
        return MomentConfig()
    if not isinstance(saved, Mapping):
        raise PredictionError(f"train_config.moments must be an object, got {type(saved).__name__}")
    try:
        return MomentConfig(**saved)
    except (TypeError, ValueError) as e:
        raise PredictionError(f"train_config.moments is not usable: {e}") from None


# ---- alignment ------------------------------------------------------------------------------


def offsets(stride: int) -> np.ndarray:
    """(10,) frames after t that predictions 0..9 of the moment at t belong to: (k+1) * stride."""
    return target_frames(0, stride)


def aligned_frames(t: int | np.ndarray, stride: int) -> np.ndarray:
    """The frames predictions 0..9 of moment(s) t belong to: (..., 10)."""
    return target_frames(t, stride)


def split_prediction(pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 20) outputs -> steer (..., 10) and motor (..., 10), the order the networks emit."""
    pred = np.asarray(pred)
    if pred.shape[-1] != OUTPUTS:
        raise ValueError(f"predictions must have {OUTPUTS} values per moment, got {pred.shape}")
    return pred[..., :N_STEPS], pred[..., N_STEPS:]


# ---- whole-run prediction -------------------------------------------------------------------

Predict = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def predict_batches(
    predict: Predict, run_path: Path, model_modes: np.ndarray, batch: int = 64
) -> Iterator[tuple[int, int, np.ndarray]]:
    """Yield (start, stop, (stop - start, 20) predictions) over every frame of a run.

    model_modes: (N,) the mode of each frame in the model's own order (`ModeMap.require`).
    The run is opened afresh (its own HDF5 handle), and moments are built in frame order so each
    decodes only its two new frames. At t = 0 frame 0 stands in for the missing frame t - 1.
    """
    with Run(run_path) as run:
        n = len(run)
        if len(model_modes) != n:
            raise PredictionError(f"{len(model_modes)} modes given for a run of {n} frames")
        images = MomentImages(run)
        x = torch.empty((batch, *INPUT_SHAPE))  # (B, 12, 94, 168), reused
        for start in range(0, n, batch):
            stop = min(start + batch, n)
            yield start, stop, predict_span(predict, images, model_modes, start, stop, x)


def predict_span(predict: Predict, images: MomentImages, model_modes: np.ndarray, start: int,
                 stop: int, x: torch.Tensor | None = None) -> np.ndarray:
    """(stop - start, 20) predictions of the moments at frames start..stop-1, one forward pass.

    The step every whole-run prediction is made of, in frame order (`predict_batches`) or in
    any order (the server's progressive chunks, nearest the playhead first). `x` is an optional
    reusable (>= stop - start, 12, 94, 168) buffer.
    """
    if x is None or x.shape[0] < stop - start:
        x = torch.empty((stop - start, *INPUT_SHAPE))  # (b, 12, 94, 168)
    for j, t in enumerate(range(start, stop)):
        images.write(t, x[j])
    modes = torch.as_tensor(np.asarray(model_modes[start:stop], dtype=np.int64))  # (b,)
    out = predict(x[: stop - start], modes)  # (b, 20)
    return out.detach().float().cpu().numpy()


def predict_run(
    predict: Predict,
    run_path: Path,
    model_modes: np.ndarray,
    batch: int = 64,
    progress: Callable[[float], None] | None = None,
) -> np.ndarray:
    """(N, 20) float32 predictions for every frame of a run, `batch` moments per forward pass.

    `predict` is the backend: a `Predictor` (PyTorch) or a `multinet.quantize.OnnxPredictor`
    (onnxruntime, fp32 or int8); both take (images (B, 12, 94, 168), modes (B,)) -> (B, 20).
    """
    n = len(model_modes)
    out = np.empty((n, OUTPUTS), np.float32)
    for start, stop, values in predict_batches(predict, run_path, model_modes, batch):
        out[start:stop] = values
        if progress is not None:
            progress(stop / n)
    return out


# ---- scores ---------------------------------------------------------------------------------


def squared_errors(outputs: np.ndarray | torch.Tensor, targets: np.ndarray | torch.Tensor
                   ) -> np.ndarray:
    """(B, 2) float64 squared error of the 10th steer and the 10th motor value of each moment.

    The mean of the two is the paper's validation error of a moment; NaN targets give NaN.
    """
    out = np.asarray(outputs.detach().cpu() if isinstance(outputs, torch.Tensor) else outputs)
    tgt = np.asarray(targets.detach().cpu() if isinstance(targets, torch.Tensor) else targets)
    idx = [STEER_10, MOTOR_10]
    return (out[:, idx].astype(np.float64) - tgt[:, idx].astype(np.float64)) ** 2  # (B, 2)


def frame_targets(steer: np.ndarray, motor: np.ndarray, stride: int) -> np.ndarray:
    """(N, 20) float32 targets of the moment at every frame; NaN past the end of the run."""
    n = len(steer)
    tf = target_frames(np.arange(n), stride)  # (N, 10)
    inside = tf < n
    idx = np.where(inside, tf, 0)
    out = np.concatenate([np.asarray(steer)[idx], np.asarray(motor)[idx]], axis=1)  # (N, 20)
    out = out.astype(np.float32)
    out[~np.concatenate([inside, inside], axis=1)] = np.nan
    return out


def frame_errors(values: np.ndarray, steer: np.ndarray, motor: np.ndarray,
                 stride: int) -> np.ndarray:
    """(N, 2) squared errors (10th steer, 10th motor) of the moment at every frame.

    NaN where the moment has no target frame (t + 10 * stride past the end) or no previous
    frame (t = 0).
    """
    errors = squared_errors(values, frame_targets(steer, motor, stride))  # (N, 2)
    if len(errors):
        errors[0] = np.nan
    return errors


@dataclass
class ModeLosses:
    """Sums of squared errors per mode; `result()` gives the losses in the API's and evaluate's
    shape: {mode: {loss, steer, motor, n}, "all": {...}} with loss = (steer + motor) / 2."""

    names: tuple[str, ...]

    def __post_init__(self) -> None:
        self.names = tuple(self.names)
        self.sums = np.zeros((len(self.names), 2), dtype=np.float64)  # (M, 2) steer, motor
        self.counts = np.zeros(len(self.names), dtype=np.int64)

    def add(self, errors: np.ndarray, modes: np.ndarray) -> None:
        """errors (B, 2) from `squared_errors`, modes (B,) indices into names."""
        modes = np.asarray(modes, dtype=np.int64)
        np.add.at(self.sums, modes, np.asarray(errors, dtype=np.float64))
        np.add.at(self.counts, modes, 1)

    def result(self) -> dict[str, dict[str, float | int | None]]:
        """Per mode and over all moments (moment-weighted); a mode with no moments: n 0, None."""
        out = {name: _loss(self.sums[i], int(self.counts[i])) for i, name in enumerate(self.names)}
        out["all"] = _loss(self.sums.sum(0), int(self.counts.sum()))
        return out

    def validation(self) -> dict:
        """The paper's validation loss in the trainer's and evaluate's shape: {"val_loss",
        "val_loss_per_mode", "val_count", "val_steer_per_mode", "val_motor_per_mode"}.

        One shape for both, so a trainer's epoch record and `evaluate` of its checkpoint are
        the same numbers; a mode with no moments reports None.
        """
        per_mode = self.result()
        overall = per_mode.pop("all")
        return {"val_loss": overall["loss"],
                "val_loss_per_mode": {m: r["loss"] for m, r in per_mode.items()},
                "val_count": {m: r["n"] for m, r in per_mode.items()},
                "val_steer_per_mode": {m: r["steer"] for m, r in per_mode.items()},
                "val_motor_per_mode": {m: r["motor"] for m, r in per_mode.items()}}


def _loss(sums: np.ndarray, n: int) -> dict[str, float | int | None]:
    if n == 0:
        return {"loss": None, "steer": None, "motor": None, "n": 0}
    steer, motor = float(sums[0]) / n, float(sums[1]) / n
    return {"loss": (steer + motor) / 2, "steer": steer, "motor": motor, "n": n}


def split_moments(run_path: Path, config: MomentConfig) -> dict[Split, np.ndarray]:
    """The frames t of the run's valid moments in each split (train, val, all), as evaluate's
    `MomentDataset` finds them (`index_run`: operation modes, gaps, the segment split)."""
    return {s: index_run(run_path, config, s).frames for s in ("train", "val", "all")}


def frame_split(n: int, moments: Mapping[str, np.ndarray]) -> list[str | None]:
    """Per frame: "train", "val", or None (no usable moment, or one straddling the split)."""
    out: list[str | None] = [None] * n
    for split in ("train", "val"):
        for t in moments[split].tolist():
            out[t] = split
    return out


def spread_top(score: np.ndarray, frames: np.ndarray, k: int = WORST,
               apart: int = APART) -> list[tuple[int, float]]:
    """The k frames with the highest score among `frames`, each at least `apart` from the others.

    Greedy, highest first: the peak of a bad stretch is listed, not its ten neighbours.
    """
    return spread_rank(score, frames, apart, k)


def spread_rank(score: np.ndarray, frames: np.ndarray, apart: int = APART,
                k: int | None = None) -> list[tuple[int, float]]:
    """Every peak of `score` among `frames`, highest first, each at least `apart` from the
    higher ones (NaN scores skipped); the first k when k is given. O(N log N): a frame is
    taken unless a higher one taken before lies within `apart - 1` frames of it."""
    frames = np.asarray(frames, dtype=np.int64)
    values = np.asarray(score, dtype=np.float64)[frames]
    keep = ~np.isnan(values)
    frames, values = frames[keep], values[keep]
    chosen: list[tuple[int, float]] = []
    if frames.size == 0:
        return chosen
    blocked = np.zeros(int(frames.max()) + apart + 1, dtype=bool)
    for i in np.argsort(-values, kind="stable"):
        f = int(frames[i])
        if not blocked[f]:
            chosen.append((f, float(values[i])))
            blocked[max(f - apart + 1, 0) : f + apart] = True
            if k is not None and len(chosen) == k:
                break
    return chosen


def pair_disagreement(a: RunPrediction, b: RunPrediction,
                      split: Split) -> tuple[np.ndarray, np.ndarray]:
    """Where two models' predictions of a run can be compared (the frames of both splits'
    moments) and their disagreement at every frame, (N,): what Compare and the queue rank."""
    return np.intersect1d(a.moments[split], b.moments[split]), disagreement(a.values, b.values)


def disagreement(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) mean squared difference of two models' 20 outputs at every frame."""
    return ((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2).mean(axis=1)


def delta_loss_percent(mtl: float, multinet: float) -> float:
    """ΔLoss% = (MTL - MultiNet) / MultiNet x 100; positive when MultiNet's loss is lower."""
    if multinet == 0:
        return math.nan
    return (mtl - multinet) / multinet * 100.0


# ---- one run, aligned and scored --------------------------------------------------------------


@dataclass(frozen=True)
class RunPrediction:
    """A model's predictions of a whole run with what follows from them: errors and splits."""

    values: np.ndarray  # (N, 20) float32: moment t's 10 steer then 10 motor
    config: MomentConfig  # the model's moment settings: stride and split
    errors: np.ndarray  # (N, 2) squared error of the 10th steer, 10th motor; NaN: no target
    moments: dict[str, np.ndarray]  # split -> frames t of the run's valid moments in it
    behavioral: np.ndarray  # (N,) the run's own mode index per frame (effective labels)

    @classmethod
    def of(cls, values: np.ndarray, run_path: Path, behavioral: np.ndarray,
           config: MomentConfig) -> RunPrediction:
        """Align and score `values` against the run's recorded steer and motor."""
        with Run(run_path) as run:
            steer, motor = np.asarray(run.steer), np.asarray(run.motor)
        return cls(values, config, frame_errors(values, steer, motor, config.stride),
                   split_moments(run_path, config), np.asarray(behavioral))

    @property
    def stride(self) -> int:
        return self.config.stride

    @property
    def error(self) -> np.ndarray:
        """(N,) the paper's validation error of each moment (mean of the two); NaN: none."""
        return self.errors.mean(axis=1)

    def losses(self, names: Sequence[str], split: Split) -> dict:
        """Per mode (the run's names) and "all": {loss, steer, motor, n} on the split's moments."""
        frames = self.moments[split]
        acc = ModeLosses(tuple(names))
        acc.add(self.errors[frames], self.behavioral[frames])
        return acc.result()


def run_scores(predictions: Mapping[str, RunPrediction], kinds: Mapping[str, str],
               names: Sequence[str], split: Split) -> dict:
    """Compare's numbers for one run: per model its losses per mode and worst moments, ΔLoss%
    when exactly one MultiNet and one MTL model are compared, and where the first two disagree
    (`top`, the split's; `values`, the (N,) disagreement at every frame, for the page's plot).
    """
    models = {}
    for name, pred in predictions.items():
        frames = pred.moments[split]
        losses = pred.losses(names, split)
        entry: dict[str, Any] = {
            "kind": kinds[name],
            "losses": losses,
            "worst": [{"frame": f, "error": e, "model": name}
                      for f, e in spread_top(pred.error, frames)],
        }
        if frames.size == 0:
            entry["note"] = (
                f"no {split} moments in this run for {name}: a moment needs frames t-1 .. "
                f"t+{N_STEPS * pred.stride} without gaps, driven in "
                f"{' or '.join(pred.config.operation_modes)} mode"
                + ("" if split == "all" else ", on one side of the train/val split")
            )
        models[name] = entry
    out: dict[str, Any] = {"modes": list(names), "models": models,
                           "delta_loss_percent": _delta(models, [*names, "all"]),
                           "disagreement": None}
    order = list(predictions)
    if len(order) >= 2:
        frames, score = pair_disagreement(predictions[order[0]], predictions[order[1]], split)
        out["disagreement"] = {"models": order[:2], "top": [
            {"frame": f, "score": v} for f, v in spread_top(score, frames)], "values": score}
    if all(m["losses"]["all"]["n"] == 0 for m in models.values()):
        out["note"] = f"the run has no {split} moments: every loss is null"
    return out


def _delta(models: Mapping[str, dict], keys: Sequence[str]) -> dict[str, float | None] | None:
    by_kind: dict[str, list[str]] = {}
    for name, m in models.items():
        by_kind.setdefault(m["kind"], []).append(name)
    if len(by_kind.get("multinet", [])) != 1 or len(by_kind.get("mtl", [])) != 1:
        return None
    mn = models[by_kind["multinet"][0]]["losses"]
    mtl = models[by_kind["mtl"][0]]["losses"]
    out: dict[str, float | None] = {}
    for key in keys:
        a, b = mtl[key]["loss"], mn[key]["loss"]
        out[key] = None if a is None or b is None else finite_or_none(delta_loss_percent(a, b))
    return out


def finite_or_none(value: float | None) -> float | None:
    """JSON has no NaN: an undefined number is None."""
    return None if value is None or not math.isfinite(value) else float(value)


__all__ = [
    "APART",
    "MOTOR_10",
    "OUTPUTS",
    "STEER_10",
    "WORST",
    "ModeLosses",
    "ModeMap",
    "ModeMapError",
    "PredictionError",
    "aligned_frames",
    "behavioral_of_run",
    "disagreement",
    "finite_or_none",
    "frame_errors",
    "frame_split",
    "frame_targets",
    "moment_config",
    "offsets",
    "pair_disagreement",
    "predict_batches",
    "predict_span",
    "RunPrediction",
    "delta_loss_percent",
    "predict_run",
    "run_scores",
    "run_model_modes",
    "spread_rank",
    "spread_top",
    "split_moments",
    "split_prediction",
    "squared_errors",
]
