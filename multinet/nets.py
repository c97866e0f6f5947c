"""Z2Color, the paper's network, in its three kinds: MultiNet, MTL, and a branched baseline.

Z2Color (Chowdhuri, Pankaj, Zipser 2019, Fig. 3):

    images (12, 94, 168) -> Conv(96, k11, s3) -> ReLU -> MaxPool(3, 2) -> BatchNorm  (96, 13, 26)
        -> [MultiNet only: concat the behavioral mode, one-hot (n_modes, 13, 26)]
        -> Conv(256, k3, s2) -> ReLU -> MaxPool(3, 2) -> BatchNorm                     (256, 2, 5)
        -> flatten (2560) -> FC 512 -> ReLU -> BatchNorm -> FC 20                      (20,)

- **MultiNet** inserts the mode after conv1's pool and BatchNorm. Concat order: the 96 image
  feature channels first, then the n_modes mode channels (channel 96 + m is all ones for mode m),
  so conv2 sees (96 + n_modes) channels.
- **MTL** is the same network with no mode input; one is trained per mode, and the mode chooses
  which network drives.
- **Branched** (Codevilla et al. 2018, the paper's concurrent work) shares the convolutional trunk
  and gives each mode its own FC head; the mode selects the head's output.

Every kind has the same call signature, `net(images, mode)` with images (B, 12, 94, 168) and
mode (B, n_modes, 13, 26) one-hot, so the trainer and the predictor never branch on the kind;
MTL simply ignores `mode`. The output is (B, 20): 10 steer values then 10 motor values.

This file holds the configuration and the modules only, no I/O.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal, get_args

import torch
from torch import nn

from multinet.moments import INPUT_SHAPE, MODE_SHAPE, N_STEPS

Kind = Literal["multinet", "mtl", "branched"]
KINDS: tuple[str, ...] = get_args(Kind)
TargetScaling = Literal["none", "zscore"]
TARGET_SCALINGS: tuple[str, ...] = get_args(TargetScaling)
N_OUTPUTS = 2 * N_STEPS  # 10 steer then 10 motor
OUTPUT_WEIGHT_SCALE = 0.1  # the last layer's initial weights, scaled: outputs start near 0.5


@dataclass(frozen=True)
class NetConfig:
    """Everything needed to rebuild a network; saved in every checkpoint's metadata.

    `mode_names` are the behavioral modes in one-hot channel order; the paper has three
    (direct, follow, furtive), and any number >= 1 works. `target_scaling` "zscore": the
    output layer learns per-output z-scores and the net undoes them itself (see `Head`), so
    every caller of the net, of a checkpoint or of a Predictor gets steer and motor in [0, 1].
    """

    kind: Kind = "multinet"
    mode_names: tuple[str, ...] = ("direct", "follow", "furtive")
    conv1_channels: int = 96
    conv2_channels: int = 256
    fc_width: int = 512
    outputs: int = N_OUTPUTS
    input_shape: tuple[int, int, int] = field(default=INPUT_SHAPE)
    target_scaling: TargetScaling = "none"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.target_scaling not in TARGET_SCALINGS:
            raise ValueError(f"target_scaling {self.target_scaling!r} is not one of "
                             f"{', '.join(TARGET_SCALINGS)}")
        if len(self.mode_names) < 1:
            raise ValueError("mode_names is empty; give at least one behavioral mode")
        if len(set(self.mode_names)) != len(self.mode_names):
            raise ValueError(f"mode_names {self.mode_names!r} repeat a name")
        object.__setattr__(self, "mode_names", tuple(self.mode_names))
        object.__setattr__(self, "input_shape", tuple(self.input_shape))

    @property
    def n_modes(self) -> int:
        return len(self.mode_names)

    def to_dict(self) -> dict:
        """JSON-able form, the inverse of `from_dict` (no target_scaling key when "none", so an
        unscaled net's checkpoint is what it was before the option existed)."""
        d = asdict(self)
        if d["target_scaling"] == "none":
            del d["target_scaling"]
        d["mode_names"] = list(self.mode_names)
        d["input_shape"] = list(self.input_shape)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> NetConfig:
        known = {k: v for k, v in d.items() if k in cls.__dataclass_fields__}
        return cls(**known)


class Conv1Block(nn.Module):
    """Conv(96, k11, s3) -> ReLU -> MaxPool(3, 2) -> BatchNorm:
    (B, 12, 94, 168) -> (B, 96, 13, 26).
    """

    def __init__(self, in_channels: int, channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, channels, kernel_size=11, stride=3)
        self.pool = nn.MaxPool2d(kernel_size=3, stride=2)
        self.bn = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bn(self.pool(torch.relu(self.conv(x))))  # (B, 96, 13, 26)


class Conv2Block(nn.Module):
    """Conv(256, k3, s2) -> ReLU -> MaxPool(3, 2) -> BatchNorm -> flatten: -> (B, 2560)."""

    def __init__(self, in_channels: int, channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, channels, kernel_size=3, stride=2)
        self.pool = nn.MaxPool2d(kernel_size=3, stride=2)
        self.bn = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.bn(self.pool(torch.relu(self.conv(x))))  # (B, 256, 2, 5)
        return torch.flatten(x, 1)  # (B, 2560)


class Head(nn.Module):
    """FC 512 -> ReLU -> BatchNorm -> FC 20: (B, 2560) -> (B, 20).

    `scaled=True` (target scaling "zscore"): fc2 gives per-output z-scores and the head returns
    z x target_std + target_mean, two (20,) buffers the trainer fills from the training split
    and the checkpoint stores with the weights. The trainer's loss is taken in z units
    (`to_z`), so each output weighs the same however little it varies (steer's std is ~0.03,
    motor's ~0.05: raw MSE barely moves the output layer); everyone else sees [0, 1] values.
    """

    def __init__(self, in_features: int, width: int, outputs: int, scaled: bool = False) -> None:
        super().__init__()
        self.fc1 = nn.Linear(in_features, width)
        self.bn = nn.BatchNorm1d(width)
        self.fc2 = nn.Linear(width, outputs)
        self.scaled = scaled
        # Steer and motor are in [0, 1] with 0.5 = straight / stopped. PyTorch's default init
        # starts the outputs at about +-0.6 around 0 (loss ~0.6); starting at 0.5 with small
        # weights (loss ~0.05) spares the first epochs learning that offset. Same for all kinds.
        with torch.no_grad():
            self.fc2.weight.mul_(OUTPUT_WEIGHT_SCALE)
            self.fc2.bias.fill_(0.0 if scaled else 0.5)  # scaled: z = 0 is the mean
        if scaled:
            self.register_buffer("target_mean", torch.full((outputs,), 0.5))
            self.register_buffer("target_std", torch.ones(outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.fc2(self.bn(torch.relu(self.fc1(x))))  # (B, 20)
        if self.scaled:
            out = out * self.target_std + self.target_mean
        return out

    def to_z(self, values: torch.Tensor) -> torch.Tensor:
        """[0, 1] steer/motor (B, 20) -> the z units fc2 learns in (identity when unscaled)."""
        if not self.scaled:
            return values
        return (values - self.target_mean) / self.target_std


def _conv_out(size: int, kernel: int, stride: int) -> int:
    return (size - kernel) // stride + 1


def feature_shapes(config: NetConfig) -> tuple[tuple[int, int], int]:
    """(H, W) after conv1's pool (where the mode goes in) and the flattened conv2 width."""
    _, h, w = config.input_shape
    h1, w1 = (_conv_out(_conv_out(s, 11, 3), 3, 2) for s in (h, w))
    h2, w2 = (_conv_out(_conv_out(s, 3, 2), 3, 2) for s in (h1, w1))
    if h2 < 1 or w2 < 1:
        raise ValueError(f"input_shape {config.input_shape} is too small for Z2Color")
    return (h1, w1), config.conv2_channels * h2 * w2


class Z2Color(nn.Module):
    """MultiNet (`insert_mode=True`) or one MTL member (`insert_mode=False`)."""

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = config
        (h1, w1), flat = feature_shapes(config)
        self.insert_mode = config.kind == "multinet"
        if self.insert_mode and (h1, w1) != MODE_SHAPE:
            raise ValueError(f"mode tensor is {MODE_SHAPE} but conv1 gives {(h1, w1)}")
        extra = config.n_modes if self.insert_mode else 0
        self.conv1 = Conv1Block(config.input_shape[0], config.conv1_channels)
        self.conv2 = Conv2Block(config.conv1_channels + extra, config.conv2_channels)
        self.head = Head(flat, config.fc_width, config.outputs,
                         scaled=config.target_scaling == "zscore")

    def forward(self, images: torch.Tensor, mode: torch.Tensor | None = None) -> torch.Tensor:
        x = self.conv1(images)  # (B, 96, 13, 26)
        if self.insert_mode:
            if mode is None:
                raise ValueError("MultiNet needs the behavioral mode tensor (B, n_modes, 13, 26)")
            x = torch.cat([x, mode.to(x.dtype)], dim=1)  # (B, 96 + n_modes, 13, 26)
        return self.head(self.conv2(x))  # (B, 20)


class Branched(nn.Module):
    """Shared conv trunk, one FC head per mode; each row takes the output of its mode's head."""

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = config
        _, flat = feature_shapes(config)
        self.conv1 = Conv1Block(config.input_shape[0], config.conv1_channels)
        self.conv2 = Conv2Block(config.conv1_channels, config.conv2_channels)
        self.heads = nn.ModuleList(
            Head(flat, config.fc_width, config.outputs, scaled=config.target_scaling == "zscore")
            for _ in range(config.n_modes)
        )

    def forward(self, images: torch.Tensor, mode: torch.Tensor | None = None) -> torch.Tensor:
        if mode is None:
            raise ValueError("the branched net needs the behavioral mode tensor to pick a head")
        features = self.conv2(self.conv1(images))  # (B, 2560)
        outs = torch.stack([head(features) for head in self.heads], dim=1)  # (B, M, 20)
        index = mode_index(mode)  # (B,)
        return outs[torch.arange(outs.shape[0], device=outs.device), index]  # (B, 20)


def heads(net: nn.Module) -> list[Head]:
    """The output heads of a net (MultiNet/MTL: one; branched: one per mode)."""
    return [m for m in net.modules() if isinstance(m, Head)]


def set_target_scaling(net: nn.Module, mean: torch.Tensor, std: torch.Tensor) -> None:
    """Fill a zscore net's (20,) target mean and std (the training split's); std floored at
    1e-4 so an output that never varies (a constant motor) does not divide by zero."""
    with torch.no_grad():
        for head in heads(net):
            if head.scaled:
                head.target_mean.copy_(mean.to(head.target_mean.dtype))
                head.target_std.copy_(std.clamp_min(1e-4).to(head.target_std.dtype))


def to_z(net: nn.Module, values: torch.Tensor) -> torch.Tensor:
    """[0, 1] outputs or targets (B, 20) -> the units the net's loss is taken in."""
    return heads(net)[0].to_z(values)


def mode_index(mode: torch.Tensor) -> torch.Tensor:
    """One-hot mode tensor (B, M, 13, 26) -> mode indices (B,) int64."""
    return mode.flatten(2).sum(2).argmax(1)  # (B,)


def mode_tensor(index: torch.Tensor, n_modes: int) -> torch.Tensor:
    """Mode indices (B,) int64 -> the one-hot mode tensor (B, M, 13, 26), float32."""
    onehot = torch.nn.functional.one_hot(index.long(), n_modes).to(torch.float32)  # (B, M)
    return onehot[:, :, None, None].expand(-1, -1, *MODE_SHAPE).contiguous()  # (B, M, 13, 26)


def build_net(config: NetConfig) -> nn.Module:
    """The network one checkpoint holds: MultiNet, one MTL member, or the branched net."""
    return Branched(config) if config.kind == "branched" else Z2Color(config)


def count_parameters(net: nn.Module) -> int:
    """Trainable parameters (BatchNorm running statistics are buffers, not counted)."""
    return sum(p.numel() for p in net.parameters() if p.requires_grad)


def parameter_counts(mode_names: tuple[str, ...] = ("direct", "follow", "furtive")) -> dict:
    """Parameters of MultiNet, of one MTL net, of all MTL nets together, and of the branched net.

    MTL trains one network per mode, so its cost is n_modes x one network.
    """
    nets = {k: build_net(NetConfig(kind=k, mode_names=mode_names)) for k in KINDS}  # type: ignore[arg-type]
    one_mtl = count_parameters(nets["mtl"])
    return {
        "multinet": count_parameters(nets["multinet"]),
        "mtl_one": one_mtl,
        "mtl_all": one_mtl * len(mode_names),
        "branched": count_parameters(nets["branched"]),
        "n_modes": len(mode_names),
    }


def prepare_for_inference(net: nn.Module, device: str | torch.device = "cpu") -> nn.Module:
    """eval mode, channels_last memory format (faster convolutions on CPU and GPU), on device.

    Call the result under `torch.inference_mode()`; inputs are converted to channels_last
    by `Predictor`, or the first conv converts them.
    """
    net = net.to(device).eval()
    return net.to(memory_format=torch.channels_last)
