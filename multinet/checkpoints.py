"""Checkpoints: trained networks as safetensors files that load without unpickling code.

A checkpoint is one network's weights plus a JSON metadata header (stored in the safetensors
header under the key "multinet"): kind, modes, epoch, seed, data split fingerprint, metrics and
`config`, the `NetConfig` that rebuilds the network. MTL trains one network per behavioral mode;
its members are separate files, `models/<group>-<mode>.safetensors` with meta["group"] and
meta["mode"], and `list_models` shows them as one model.

`Predictor` is the one way to predict with any kind: `predictor(images, modes)`; MTL routes
each row to the network of its mode.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import safetensors
import safetensors.torch
import torch
from torch import nn

from multinet.atomic import fsync_dir
from multinet.h5_safety import json_depth  # the one bounded-nesting scan of JSON text
from multinet.links import stays_inside
from multinet.nets import NetConfig, build_net, mode_tensor, prepare_for_inference

META_KEY = "multinet"
FORMAT = "multinet-view checkpoint v1"


class CheckpointError(ValueError):
    """A checkpoint file that is missing, not safetensors, or lacks multinet metadata."""


class NotOurs(CheckpointError):
    """A file that is no multinet checkpoint at all (not safetensors, or no multinet metadata)."""


def write_atomic(path: Path, data: bytes) -> None:
    """Write bytes to path via a temp file in the same folder, fsync, rename: never half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a checkpoint is as readable as any file
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def _unwrap(model: nn.Module) -> nn.Module:
    """The network inside DistributedDataParallel (or torch.compile), so keys have no prefix."""
    model = getattr(model, "module", model)
    return getattr(model, "_orig_mod", model)


SCALE_SUFFIX = ".int8_scale"  # a weight stored as int8 has its per-channel scale beside it
INT8_WEIGHTS = "int8 per output channel, symmetric; the rest float16"


def save_checkpoint(
    path: Path, model: nn.Module, meta: dict, *, dtype: torch.dtype | None = None
) -> None:
    """Save weights + JSON metadata atomically; `dtype=torch.float16` halves the file size,
    `dtype=torch.int8` quarters it (`int8_weights`: what the shipped sample models use, so five
    networks fit the repository's budget).

    meta must be JSON-able and hold "config" (a NetConfig dict) so the net can be rebuilt.
    """
    net = _unwrap(model)
    if "config" not in meta:
        config = getattr(net, "config", None)
        if not isinstance(config, NetConfig):
            raise CheckpointError("meta has no 'config' and the model carries no NetConfig")
        meta = {**meta, "config": config.to_dict()}
    state = {k: v.detach().to("cpu") for k, v in net.state_dict().items()}
    if dtype == torch.int8:
        tensors = int8_weights(state)
        meta = {**meta, "weights": INT8_WEIGHTS}
    else:
        tensors = {k: (t.to(dtype) if dtype is not None and t.is_floating_point() else t)
                   .contiguous() for k, t in state.items()}
    header = {"format": FORMAT, META_KEY: json.dumps({**meta, "format": FORMAT})}
    write_atomic(Path(path), safetensors.torch.save(tensors, metadata=header))


def int8_weights(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Conv and linear weights (2 dims or more) as int8 with a float32 scale per output
    channel (weight ~= int8 x scale, the largest |weight| of a channel at 127); every other
    float tensor (biases, BatchNorm, the heads' z-score buffers) as float16. Weight-only: the
    net still computes in float32 once loaded, so only the rounding of the weights moves its
    outputs (docs/TRAINING.md gives the shipped models' losses before and after)."""
    out: dict[str, torch.Tensor] = {}
    for key, t in state.items():
        if t.is_floating_point() and t.dim() >= 2:
            w = t.float().reshape(t.shape[0], -1)
            scale = (w.abs().amax(dim=1) / 127.0).clamp_min(1e-12)  # (channels,)
            out[key] = torch.round(w / scale[:, None]).clamp(-127, 127).to(torch.int8) \
                .reshape(t.shape).contiguous()
            out[key + SCALE_SUFFIX] = scale.contiguous()
        else:
            out[key] = (t.to(torch.float16) if t.is_floating_point() else t).contiguous()
    return out


def _dequantize(tensors: dict[str, torch.Tensor], name: str) -> dict[str, torch.Tensor]:
    """Undo `int8_weights`: each int8 weight times its scale; a scale without its weight, or
    of the wrong length, is a broken file (said, not loaded)."""
    out = {k: v for k, v in tensors.items() if not k.endswith(SCALE_SUFFIX)}
    for key in [k for k in tensors if k.endswith(SCALE_SUFFIX)]:
        base, scale = key[: -len(SCALE_SUFFIX)], tensors[key].float()
        weight = out.get(base)
        if weight is None or weight.dtype != torch.int8 or scale.dim() != 1 \
                or weight.dim() < 2 or scale.shape[0] != weight.shape[0]:
            raise CheckpointError(f"{name}: {key} does not fit an int8 weight {base}")
        out[base] = weight.float() * scale.reshape(-1, *([1] * (weight.dim() - 1)))
    bare = [k for k, v in out.items() if v.dtype == torch.int8]
    if bare:  # an int8 weight with no scale would load as its raw integers: wrong, not ours
        raise CheckpointError(f"{name}: {bare[0]} is int8 without its {SCALE_SUFFIX}")
    return out


MAX_META_BYTES = 1 << 20  # a checkpoint's metadata is a few kB; more is not ours
MAX_META_DEPTH = 32  # nesting of JSON objects and lists in it


def read_meta(path: Path) -> dict:
    """The metadata of a checkpoint, reading only its header (fast: no weights are loaded).

    Every checkpoint is untrusted: the JSON is parsed within size and depth limits and must be
    an object whose `kind`, `modes`, `mode` and `config` make sense, or CheckpointError says
    which field is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        with safetensors.safe_open(str(path), framework="pt") as f:
            header = f.metadata() or {}
    except Exception as e:  # safetensors raises its own error types for a bad header
        raise NotOurs(f"{path} is not a safetensors checkpoint: {e}") from None
    if META_KEY not in header:
        raise NotOurs(f"{path} has no multinet metadata; was it saved by multinet-view?")
    return check_meta(_parse_json(header[META_KEY], path), path)


def _parse_json(text: str, path: Path) -> object:
    if len(text) > MAX_META_BYTES:
        raise CheckpointError(f"{path.name}: metadata of {len(text)} bytes, over the limit of "
                              f"{MAX_META_BYTES}")
    if text.count("[") + text.count("{") > MAX_META_DEPTH and json_depth(text) > MAX_META_DEPTH:
        raise CheckpointError(f"{path.name}: metadata nested {json_depth(text)} deep, over the "
                              f"limit of {MAX_META_DEPTH}")
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as e:
        raise CheckpointError(f"{path.name}: metadata is not valid JSON ({e})") from None


def check_meta(meta: object, path: Path) -> dict:
    """The fields list_models and load_checkpoint rely on, checked; CheckpointError names one."""
    from multinet.modes import BEHAVIORAL_NAMES

    name = Path(path).name
    if not isinstance(meta, dict):
        raise CheckpointError(f"{name}: metadata must be a JSON object, not {type(meta).__name__}")
    kind = meta.get("kind", "multinet")
    if kind not in ("multinet", "mtl", "branched"):
        raise CheckpointError(f"{name}: kind {kind!r} is not multinet, mtl or branched")
    config = meta.get("config")
    if not isinstance(config, dict):
        raise CheckpointError(f"{name}: metadata has no 'config' object (the network's shape)")
    modes = meta.get("modes") or config.get("mode_names")
    if (not isinstance(modes, list) or not modes
            or not all(isinstance(m, str) and m in BEHAVIORAL_NAMES for m in modes)):
        raise CheckpointError(f"{name}: 'modes' must be a list of {', '.join(BEHAVIORAL_NAMES)}, "
                              f"got {str(modes)[:80]}")
    if kind == "mtl" and meta.get("mode") not in modes:
        raise CheckpointError(f"{name}: an MTL network must name its 'mode', one of {modes}; "
                              f"got {str(meta.get('mode'))[:40]}")
    net_config(config, kind, name)
    return meta


MAX_SIZE_FACTOR = 4  # a width or channel count over 4x Z2Color's is no checkpoint of ours


def net_config(config: dict, kind: str, name: str) -> NetConfig:
    """The NetConfig a checkpoint declares, checked before anything is allocated for it.

    Its kind must be the metadata's, its widths and channel counts at most MAX_SIZE_FACTOR x the
    defaults, its input shape Z2Color's: else CheckpointError (a declared fc_width of 10**6
    would allocate gigabytes before one weight is read).
    """
    default = NetConfig()
    for key in ("conv1_channels", "conv2_channels", "fc_width", "outputs"):
        value = config.get(key, getattr(default, key))
        most = MAX_SIZE_FACTOR * getattr(default, key)
        if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= most:
            raise CheckpointError(f"{name}: config {key} must be a whole number from 1 to "
                                  f"{most}, got {str(value)[:40]}")
    names = config.get("mode_names", list(default.mode_names))
    if (not isinstance(names, list) or len(names) > MAX_SIZE_FACTOR * default.n_modes
            or not all(isinstance(m, str) for m in names)):
        raise CheckpointError(f"{name}: config mode_names must be a list of at most "
                              f"{MAX_SIZE_FACTOR * default.n_modes} names, got {str(names)[:80]}")
    shape = config.get("input_shape", list(default.input_shape))
    if shape != list(default.input_shape):
        raise CheckpointError(f"{name}: config input_shape must be {list(default.input_shape)}, "
                              f"got {str(shape)[:40]}")
    try:
        built = NetConfig.from_dict(config)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{name}: config is not a network's shape ({e})") from None
    if built.kind != kind:
        raise CheckpointError(f"{name}: config kind {built.kind!r} is not the metadata's {kind!r}")
    return built


def load_checkpoint(path: Path, device: str | torch.device = "cpu") -> tuple[nn.Module, dict]:
    """Rebuild the network from meta["config"] and load its weights (as float32), in eval mode."""
    meta = read_meta(path)
    config = net_config(meta["config"], meta.get("kind", "multinet"), Path(path).name)
    net = build_net(config)
    tensors = _dequantize(safetensors.torch.load_file(str(path), device="cpu"), Path(path).name)
    reference = net.state_dict()
    tensors = {k: v.to(reference[k].dtype) if k in reference else v for k, v in tensors.items()}
    missing, unexpected = net.load_state_dict(tensors, strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"{path} does not fit a {config.kind} net: missing {missing[:3]}, "
            f"unexpected {unexpected[:3]}"
        )
    return net.to(device).eval(), meta


def requantize_checkpoint(src: Path, dst: Path, dtype: torch.dtype) -> None:
    """A copy of a checkpoint with its weights stored as `dtype` (float16, or int8 weights);
    the metadata, history and split are the original's."""
    net, meta = load_checkpoint(src)
    save_checkpoint(dst, net, {k: v for k, v in meta.items() if k not in ("format", "weights")},
                    dtype=dtype)


@dataclass
class ModelInfo:
    """One trained model as a user sees it: MultiNet, branched, or an MTL group of networks.

    A checkpoint that cannot be read is listed too, with `error` saying why (kind "unknown"),
    so one bad file never hides the good ones.
    """

    name: str
    kind: Literal["multinet", "mtl", "branched", "unknown"]
    paths: list[Path]
    modes: list[str]
    meta: dict = field(default_factory=dict)
    error: str | None = None


def list_models(folder: Path) -> list[ModelInfo]:
    """Every model in folder; the per-mode MTL files of one training become ONE entry.

    Files that are not safetensors, or have no multinet metadata, are skipped (not ours); a
    multinet checkpoint whose metadata is broken is listed with its error. MTL groups list their
    paths in mode order; a group missing some mode's file is still listed (it predicts for the
    modes it has).
    """
    folder = Path(folder)
    singles: list[ModelInfo] = []
    groups: dict[str, list[tuple[Path, dict]]] = {}
    for path in sorted(folder.glob("*.safetensors")):
        if not stays_inside(path, folder):  # a link out of models/ is not ours to read
            continue
        try:
            meta = read_meta(path)
        except CheckpointError as e:
            if not isinstance(e, NotOurs):
                singles.append(ModelInfo(path.stem, "unknown", [path], [], {}, str(e)))
            continue
        modes = list(meta.get("modes") or meta["config"]["mode_names"])
        if meta.get("kind") == "mtl":
            groups.setdefault(str(meta.get("group", path.stem))[:128], []).append((path, meta))
        else:
            singles.append(ModelInfo(path.stem, meta.get("kind", "multinet"), [path], modes, meta))
    for group, members in groups.items():
        first = members[0][1]
        modes = list(first.get("modes") or first["config"]["mode_names"])
        members.sort(key=lambda pm: modes.index(pm[1]["mode"]) if pm[1]["mode"] in modes
                     else len(modes))
        meta = {**first, "members": {m["mode"]: p.name for p, m in members}}
        singles.append(ModelInfo(group, "mtl", [p for p, _ in members], modes, meta))
    return sorted(singles, key=lambda info: info.name)


class Predictor:
    """Predict (B, 20) steer+motor from images and mode indices, whatever the kind.

    Networks are in eval mode, channels_last, and run under torch.inference_mode().
    """

    def __init__(self, name: str, kind: str, nets: dict[int, nn.Module], modes: Sequence[str],
                 device: str | torch.device = "cpu") -> None:
        self.name = name
        self.kind = kind
        self.modes = list(modes)
        self.device = torch.device(device)
        self.nets = {m: prepare_for_inference(n, self.device) for m, n in nets.items()}

    def __call__(self, images: torch.Tensor, modes: torch.Tensor) -> torch.Tensor:
        """images (B, 12, 94, 168) float, modes (B,) int64 -> (B, 20) float32 on the CPU."""
        modes = torch.as_tensor(modes, dtype=torch.int64).reshape(-1)
        if modes.numel() and (int(modes.min()) < 0 or int(modes.max()) >= len(self.modes)):
            raise ValueError(f"mode index outside 0..{len(self.modes) - 1}: {modes.tolist()}")
        with torch.inference_mode():
            x = images.to(self.device, torch.float32).contiguous(memory_format=torch.channels_last)
            onehot = mode_tensor(modes, len(self.modes)).to(self.device)  # (B, M, 13, 26)
            if self.kind != "mtl":
                return self.nets[0](x, onehot).float().cpu()  # (B, 20)
            out = torch.empty((x.shape[0], 20), dtype=torch.float32, device=self.device)
            for m in modes.unique().tolist():
                if m not in self.nets:
                    raise ValueError(f"{self.name} has no network for mode {self.modes[m]!r}")
                rows = (modes == m).to(self.device)
                out[rows] = self.nets[m](x[rows], None).float()  # (b, 20)
            return out.cpu()

    def as_policy(self) -> Callable[[torch.Tensor | np.ndarray, int], np.ndarray]:
        """A function (12, 94, 168) images, mode index -> (20,) numpy, for closed-loop drives."""

        def policy(images: torch.Tensor | np.ndarray, mode: int) -> np.ndarray:
            x = torch.as_tensor(images, dtype=torch.float32)[None]  # (1, 12, 94, 168)
            return self(x, torch.tensor([int(mode)]))[0].numpy()  # (20,)

        return policy


def load_predictor(info: ModelInfo, device: str | torch.device = "cpu") -> Predictor:
    """Load every network of a listed model into one Predictor."""
    if info.error is not None:
        raise CheckpointError(f"{info.name} cannot be loaded: {info.error}")
    if info.kind == "mtl":
        nets: dict[int, nn.Module] = {}
        for path in info.paths:
            net, meta = load_checkpoint(path, device)
            if meta.get("mode") not in info.modes:
                raise CheckpointError(
                    f"{path} names mode {meta.get('mode')!r}, not one of {info.modes}")
            nets[info.modes.index(meta["mode"])] = net
    else:
        nets = {0: load_checkpoint(info.paths[0], device)[0]}
    return Predictor(info.name, info.kind, nets, info.modes, device)
