"""Data moments: what the network sees and what it must predict at one instant of a run.

A moment at frame t is the paper's unit of training data: four RGB images, left and right at
t-1 and t, stacked as 12 channels; the behavioral mode as a one-hot 3x13x26 tensor; and as
targets the next 10 steer then 10 motor values, `stride` frames apart.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

INPUT_SHAPE = (12, 94, 168)  # channels: L(t-1) RGB, R(t-1) RGB, L(t) RGB, R(t) RGB
MODE_SHAPE = (13, 26)  # the spatial size of conv1's output after its max pool
N_STEPS = 10  # predicted steer and motor values per moment


def images_to_input(
    left_prev: np.ndarray, right_prev: np.ndarray, left: np.ndarray, right: np.ndarray
) -> torch.Tensor:
    """Four HxWx3 uint8 frames -> the 12x94x168 float input in [-0.5, 0.5].

    Channel order is [L(t-1), R(t-1), L(t), R(t)], each RGB. Frames larger (or smaller) than
    94x168 are resized with area averaging, as the car's camera frames would be.
    """
    stack = np.concatenate([left_prev, right_prev, left, right], axis=2)  # (H, W, 12) uint8
    x = torch.from_numpy(np.ascontiguousarray(stack)).permute(2, 0, 1).float()  # (12, H, W)
    if x.shape[1:] != INPUT_SHAPE[1:]:
        x = F.interpolate(x[None], size=INPUT_SHAPE[1:], mode="area")[0]
    return x.div_(255.0).sub_(0.5)  # (12, 94, 168)


def mode_to_input(mode: int, n_modes: int = 3) -> torch.Tensor:
    """The behavioral mode as an n_modes x 13 x 26 one-hot tensor (channel `mode` all ones)."""
    if not 0 <= mode < n_modes:
        raise ValueError(f"behavioral mode {mode} outside 0..{n_modes - 1}")
    out = torch.zeros((n_modes, *MODE_SHAPE))
    out[mode] = 1.0
    return out  # (n_modes, 13, 26)
