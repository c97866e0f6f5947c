"""A real MultiNet that cannot hear the mode: the conv2 weights that read the one-hot are zero.

MultiNet concatenates the mode one-hot after conv1 (channels 96.. of conv2's input,
`multinet.nets.Z2Color`); with those input channels' weights at 0 every mode gives the same
outputs bit for bit, so its mode sensitivity must be exactly 0. Used by the counterfactual
tests at every level (core, API, CLI, browser).
"""

from __future__ import annotations

from pathlib import Path

import torch

from multinet.checkpoints import save_checkpoint
from multinet.nets import NetConfig, Z2Color, build_net

MODES = ["direct", "follow", "furtive"]


def mode_blind_net(seed: int = 0) -> Z2Color:
    """A seeded untrained MultiNet whose mode channels have zero weight in conv2."""
    torch.manual_seed(seed)
    net = build_net(NetConfig(kind="multinet", mode_names=tuple(MODES)))
    assert isinstance(net, Z2Color)
    image_channels = net.config.conv1_channels
    with torch.no_grad():
        net.conv2.conv.weight[:, image_channels:] = 0.0  # (256, 3, 3, 3): the one-hot's weights
    return net.eval()


def write_mode_blind(folder: Path, name: str = "blind") -> Path:
    """The mode-blind MultiNet as a real checkpoint in a workspace's models/."""
    path = Path(folder) / f"{name}.safetensors"
    save_checkpoint(path, mode_blind_net(), {"kind": "multinet", "modes": MODES, "epoch": 1})
    return path
