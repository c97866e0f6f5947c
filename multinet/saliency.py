"""Saliency per behavioral mode: which pixels of a moment's four images drove its 10th steer and
its 10th motor value, under each mode the model knows.

The method is **gradient x input** (Simonyan et al. 2013; Shrikumar et al. 2016): for an output
y and the network's input x (12 x 94 x 168, scaled to [-0.5, 0.5]), the map is |dy/dx * x|,
summed over each image's three colour channels. Because x = 0 is a mid-grey image, dy/dx * x is
the first-order share of each pixel in how far y is from what a grey moment would give.

Why this method and not occlusion or SmoothGrad:

- cost: one forward and ONE backward pass explain both outputs under every mode at once. The
  moment is repeated 2 x M times (M modes; one copy per mode and output), every copy's output
  is summed into one scalar, and since in eval mode every row of a batch is independent
  (BatchNorm uses its running statistics), the gradient of the sum on copy i is the gradient
  of copy i's own output. Occlusion needs a forward pass per patch (hundreds a moment) and
  SmoothGrad one per noise sample (tens). Measured on the project's loaded 2-core machine
  (benchmarks/saliency_bench.py, one torch thread): 210 ms a moment for all three modes and
  both outputs of the sample MultiNet, 5x predicting the moment under the three modes; an
  8 x 8 occlusion grid over the four images took 3.8 s for ONE mode.
- exactness: an image the network does not read (its conv1 weights are zero) gets a gradient of
  exactly 0, so its map is exactly 0, not "small". Occlusion of such an image also changes
  nothing, but only up to float rounding of a second forward pass.

The MultiNet mode enters after conv1 as a constant one-hot plane; it changes the maps through
every layer after it, so the same images give different maps per mode. For MTL each mode's own
network is asked; for the branched net each mode's head.

This module knows nothing of HTTP or viewers; `heat_uint8` is the one scaling to 8-bit that
the API and the Rerun export both use.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from multinet.checkpoints import Predictor
from multinet.moments import INPUT_SHAPE
from multinet.nets import mode_tensor
from multinet.predict import MOTOR_10, STEER_10

METHOD = "gradient x input"
IMAGES = ("left t-1", "right t-1", "left t", "right t")  # the 12 input channels, 3 per image
OUTPUTS = ("steer", "motor")  # the 10th steer and the 10th motor value
OUTPUT_INDEX = (STEER_10, MOTOR_10)
DISPLAY_PERCENTILE = 99.5  # of the non-zero pixels: 255 in `heat_uint8`; a few hot pixels clip


class SaliencyError(ValueError):
    """Saliency cannot be computed as asked (a mode the model has no network for, say)."""


@dataclass(frozen=True)
class Saliency:
    """The maps of one moment: `maps[m, o, i]` is image i's map for output o under mode m."""

    modes: tuple[str, ...]  # the model's mode names the maps are for, in order
    maps: np.ndarray  # (M, 2, 4, 94, 168) float32 >= 0
    values: np.ndarray  # (M, 2) the 10th steer and motor the maps explain, per mode

    def shares(self) -> np.ndarray:
        """(M, 2, 4) each image's fraction of a map's total; 0 where the total is 0."""
        totals = self.maps.sum(axis=(3, 4), dtype=np.float64)  # (M, 2, 4)
        whole = totals.sum(axis=2, keepdims=True)  # (M, 2, 1)
        return np.divide(totals, whole, out=np.zeros_like(totals), where=whole > 0)


def _explain(net: torch.nn.Module, x: torch.Tensor, onehot: torch.Tensor | None,
             outputs: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """|d out[i, outputs[i]] / d x[i] * x[i]| per row, summed over RGB: (B, 4, H, W), and the
    (B,) outputs explained. One forward and one backward pass for the whole batch."""
    x = x.detach().clone().contiguous(memory_format=torch.channels_last).requires_grad_(True)
    with torch.enable_grad():
        out = net(x, onehot)  # (B, 20)
        picked = out[torch.arange(out.shape[0]), outputs]  # (B,)
        (grad,) = torch.autograd.grad(picked.sum(), x)
    attribution = (grad * x.detach()).abs()  # (B, 12, H, W)
    b, _, h, w = attribution.shape
    maps = attribution.reshape(b, len(IMAGES), 3, h, w).sum(dim=2)  # (B, 4, H, W)
    return maps.float().cpu().numpy(), picked.detach().float().cpu().numpy()


def moment_saliency(predictor: Predictor, images: torch.Tensor,
                    modes: Sequence[int] | None = None) -> Saliency:
    """Gradient x input maps of one moment's (12, 94, 168) images under the model's modes.

    `modes`: indices into `predictor.modes` (default: all it has a network for).
    """
    if tuple(images.shape) != INPUT_SHAPE:
        raise SaliencyError(f"a moment's images are {INPUT_SHAPE}, got {tuple(images.shape)}")
    n_modes = len(predictor.modes)
    chosen = list(range(n_modes)) if modes is None else [int(m) for m in modes]
    if predictor.kind == "mtl":
        if modes is None:
            chosen = [m for m in chosen if m in predictor.nets]
        lacking = [predictor.modes[m] for m in chosen if m not in predictor.nets]
        if lacking:
            raise SaliencyError(f"{predictor.name} has no network for mode(s) {lacking}")
    if not chosen or min(chosen) < 0 or max(chosen) >= n_modes:
        raise SaliencyError(f"modes must be indices in 0..{n_modes - 1}, got {chosen}")
    x = images.to(predictor.device, torch.float32)[None]  # (1, 12, 94, 168)
    per_output = torch.tensor(OUTPUT_INDEX, device=predictor.device)  # (2,)
    maps = np.empty((len(chosen), len(OUTPUTS), len(IMAGES), *INPUT_SHAPE[1:]), np.float32)
    values = np.empty((len(chosen), len(OUTPUTS)), np.float32)
    if predictor.kind == "mtl":  # one network per mode: a batch of the two outputs each
        for row, m in enumerate(chosen):
            maps[row], values[row] = _explain(predictor.nets[m], x.expand(2, -1, -1, -1), None,
                                              per_output)
    else:  # one network: every (mode, output) pair in one batch
        k = len(chosen)
        index = torch.tensor(chosen, device=predictor.device).repeat_interleave(2)  # (2k,)
        onehot = mode_tensor(index, n_modes).to(predictor.device)  # (2k, M, 13, 26)
        got, picked = _explain(predictor.nets[0], x.expand(2 * k, -1, -1, -1), onehot,
                               per_output.repeat(k))
        maps[:] = got.reshape(k, 2, len(IMAGES), *INPUT_SHAPE[1:])
        values[:] = picked.reshape(k, 2)
    return Saliency(tuple(predictor.modes[m] for m in chosen), maps, values)


def heat_uint8(maps: np.ndarray) -> tuple[np.ndarray, float]:
    """Maps (..., 4, H, W) of one output -> uint8 heat and the value that 255 stands for.

    The four images share one scale, so an image that mattered less looks fainter, and a map
    that is 0 stays exactly 0. The scale is the DISPLAY_PERCENTILE of the non-zero pixels (a
    gradient map's few hottest pixels would otherwise leave the rest black).
    """
    maps = np.asarray(maps, dtype=np.float32)
    nonzero = maps[maps > 0]
    if nonzero.size == 0:
        return np.zeros(maps.shape, np.uint8), 0.0
    scale = float(np.percentile(nonzero, DISPLAY_PERCENTILE))
    if scale <= 0:
        scale = float(nonzero.max())
    heat = np.clip(np.rint(maps / scale * 255.0), 0, 255).astype(np.uint8)
    heat[maps > 0] = np.maximum(heat[maps > 0], 1)  # anything read shows, however faint
    return heat, scale


def run_saliency(predictor: Predictor, run_path: Path, model_modes: np.ndarray,
                 frames: Sequence[int], output: str = "steer",
                 progress: Callable[[float], None] | None = None) -> np.ndarray:
    """8-bit maps (F, 4, 94, 168) of one output at `frames` of a run, each under the frame's
    own mode (`model_modes`: (N,) the model's mode index per frame, `ModeMap.require`).

    For a recording's saliency layer: one mode a moment, so each costs a batch of 2, not 2 x M.
    """
    from multinet.moment_images import MomentImages
    from multinet.runs import Run

    if output not in OUTPUTS:
        raise SaliencyError(f"output {output!r}: choose {' or '.join(OUTPUTS)}")
    o = OUTPUTS.index(output)
    frames = [int(t) for t in frames]
    out = np.zeros((len(frames), len(IMAGES), *INPUT_SHAPE[1:]), np.uint8)
    x = torch.empty(INPUT_SHAPE)  # (12, 94, 168), reused
    with Run(run_path) as run:
        if len(model_modes) != len(run):
            raise SaliencyError(f"{len(model_modes)} modes given for a run of {len(run)} frames")
        images = MomentImages(run)
        for i, t in enumerate(frames):
            images.write(t, x)
            maps = moment_saliency(predictor, x, modes=[int(model_modes[t])]).maps[0, o]
            out[i] = heat_uint8(maps)[0]
            if progress is not None:
                progress((i + 1) / len(frames))
    return out


__all__ = [
    "DISPLAY_PERCENTILE",
    "IMAGES",
    "METHOD",
    "OUTPUTS",
    "Saliency",
    "SaliencyError",
    "heat_uint8",
    "moment_saliency",
    "run_saliency",
]
