"""Weight-only int8 checkpoints (the shipped sample models): a quarter of the float32 size, the
same network within the rounding of its weights, and a file whose scales do not fit its weights
is refused, not loaded."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import safetensors.torch
import torch

from multinet.checkpoints import (
    SCALE_SUFFIX,
    CheckpointError,
    load_checkpoint,
    read_meta,
    requantize_checkpoint,
    save_checkpoint,
)
from multinet.nets import NetConfig, build_net, mode_tensor


def _net(kind: str) -> torch.nn.Module:
    torch.manual_seed(3)
    return build_net(NetConfig(kind=kind)).eval()


@pytest.mark.parametrize("kind", ["multinet", "branched"])
def test_int8_weights_are_a_quarter_and_predict_as_the_float32_net(kind: str,
                                                                   tmp_path: Path) -> None:
    net = _net(kind)
    save_checkpoint(tmp_path / "f32.safetensors", net, {"kind": kind})
    requantize_checkpoint(tmp_path / "f32.safetensors", tmp_path / "i8.safetensors", torch.int8)
    f32, i8 = ((tmp_path / n).stat().st_size for n in ("f32.safetensors", "i8.safetensors"))
    assert i8 < 0.27 * f32, (f32, i8)
    loaded, meta = load_checkpoint(tmp_path / "i8.safetensors")
    assert meta["weights"].startswith("int8") and meta["kind"] == kind
    x = torch.rand(4, 12, 94, 168, generator=torch.Generator().manual_seed(1)) - 0.5
    modes = torch.tensor([0, 1, 2, 0])
    with torch.no_grad():
        want, got = net(x, mode_tensor(modes, 3)), loaded(x, mode_tensor(modes, 3))
    spread = float(want.std())
    assert spread > 0
    assert float((got - want).abs().max()) < 0.05 * spread, (float((got - want).abs().max()),
                                                             spread)
    assert not torch.equal(got, want)  # it is rounded: the test would notice a silent fp32 copy


def test_a_scale_that_does_not_fit_its_weight_is_refused(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "i8.safetensors", _net("multinet"), {"kind": "multinet"},
                    dtype=torch.int8)
    tensors = safetensors.torch.load_file(str(tmp_path / "i8.safetensors"))
    key = next(k for k in tensors if k.endswith(SCALE_SUFFIX))
    tensors[key] = tensors[key][:-1].contiguous()
    meta = read_meta(tmp_path / "i8.safetensors")
    header = {"format": meta["format"], "multinet": json.dumps(meta)}
    safetensors.torch.save_file(tensors, str(tmp_path / "bad.safetensors"), metadata=header)
    with pytest.raises(CheckpointError, match="does not fit an int8 weight"):
        load_checkpoint(tmp_path / "bad.safetensors")


def test_an_int8_weight_without_its_scale_is_refused(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "i8.safetensors", _net("multinet"), {"kind": "multinet"},
                    dtype=torch.int8)
    tensors = safetensors.torch.load_file(str(tmp_path / "i8.safetensors"))
    del tensors[next(k for k in tensors if k.endswith(SCALE_SUFFIX))]
    meta = read_meta(tmp_path / "i8.safetensors")
    header = {"format": meta["format"], "multinet": json.dumps(meta)}
    safetensors.torch.save_file(tensors, str(tmp_path / "bare.safetensors"), metadata=header)
    with pytest.raises(CheckpointError, match="without its"):
        load_checkpoint(tmp_path / "bare.safetensors")
