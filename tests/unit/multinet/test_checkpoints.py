"""Checkpoints: safetensors with metadata, no unpickling, MTL groups as one model, Predictor."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import safetensors
import torch

from multinet.checkpoints import (
    CheckpointError,
    list_models,
    load_checkpoint,
    load_predictor,
    read_meta,
    save_checkpoint,
)
from multinet.nets import NetConfig, build_net, mode_tensor

MODES = ["direct", "follow", "furtive"]


def _net(kind: str, seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    net = build_net(NetConfig(kind=kind))
    with torch.no_grad():  # non-trivial BatchNorm statistics, so they must round-trip too
        for m in net.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 2.0)
    return net.eval()


def _images(b: int = 3) -> torch.Tensor:
    return torch.rand(b, 12, 94, 168, generator=torch.Generator().manual_seed(5)) - 0.5


def _save_mtl(folder: Path, group: str) -> list[torch.nn.Module]:
    nets = []
    for i, mode in enumerate(MODES):
        net = _net("mtl", 10 + i)
        meta = {"kind": "mtl", "modes": MODES, "group": group, "mode": mode, "epoch": 1}
        save_checkpoint(folder / f"{group}-{mode}.safetensors", net, meta)
        nets.append(net)
    return nets


def test_round_trip_weights_and_meta(tmp_path: Path) -> None:
    net = _net("multinet", 0)
    path = tmp_path / "m.safetensors"
    save_checkpoint(path, net, {"kind": "multinet", "modes": MODES, "epoch": 3, "seed": 7})
    loaded, meta = load_checkpoint(path)
    assert meta["epoch"] == 3 and meta["seed"] == 7
    assert NetConfig.from_dict(meta["config"]) == net.config
    images, modes = _images(), mode_tensor(torch.tensor([0, 1, 2]), 3)
    with torch.no_grad():
        assert torch.equal(loaded(images, modes), net(images, modes))
    assert not list(tmp_path.glob("*.tmp")), "no temp file left behind"


def test_file_is_plain_safetensors_with_json_header(tmp_path: Path) -> None:
    path = tmp_path / "m.safetensors"
    save_checkpoint(path, _net("mtl", 0), {"kind": "mtl", "group": "g", "mode": "direct"})
    with safetensors.safe_open(str(path), framework="pt") as f:
        meta = json.loads(f.metadata()["multinet"])
        assert "conv1.conv.weight" in f.keys()
    assert meta["config"]["kind"] == "mtl"
    assert read_meta(path)["group"] == "g"


def test_float16_halves_the_file_and_loads_as_float32(tmp_path: Path) -> None:
    net = _net("multinet", 0)
    full, half = tmp_path / "full.safetensors", tmp_path / "half.safetensors"
    save_checkpoint(full, net, {"kind": "multinet"})
    save_checkpoint(half, net, {"kind": "multinet"}, dtype=torch.float16)
    assert half.stat().st_size < 0.55 * full.stat().st_size
    loaded, _ = load_checkpoint(half)
    assert loaded.conv1.conv.weight.dtype == torch.float32
    images, modes = _images(), mode_tensor(torch.tensor([0, 1, 2]), 3)
    with torch.no_grad():
        assert torch.allclose(loaded(images, modes), net(images, modes), atol=2e-2)


def test_not_a_checkpoint_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not safetensors at all")
    with pytest.raises(CheckpointError, match="not a safetensors"):
        load_checkpoint(bad)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.safetensors")


def test_list_models_groups_mtl_members(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "multinet-sample.safetensors", _net("multinet", 0),
                    {"kind": "multinet", "modes": MODES})
    _save_mtl(tmp_path, "mtl-sample")
    (tmp_path / "junk.safetensors").write_bytes(b"junk")
    models = list_models(tmp_path)
    assert [(m.name, m.kind) for m in models] == [("mtl-sample", "mtl"),
                                                  ("multinet-sample", "multinet")]
    mtl = models[0]
    assert [p.name for p in mtl.paths] == [f"mtl-sample-{m}.safetensors" for m in MODES]
    assert mtl.modes == MODES


def test_mtl_predictor_routes_each_row_to_its_modes_net(tmp_path: Path) -> None:
    nets = _save_mtl(tmp_path, "g")
    predictor = load_predictor(list_models(tmp_path)[0])
    images, modes = _images(4), torch.tensor([2, 0, 1, 2])
    out = predictor(images, modes)
    assert out.shape == (4, 20)
    with torch.no_grad():
        for row, mode in enumerate(modes.tolist()):
            expected = nets[mode](images[row : row + 1], None)[0]
            assert torch.allclose(out[row], expected, atol=1e-5)


def test_multinet_predictor_and_policy(tmp_path: Path) -> None:
    net = _net("multinet", 0)
    save_checkpoint(tmp_path / "mn.safetensors", net, {"kind": "multinet", "modes": MODES})
    predictor = load_predictor(list_models(tmp_path)[0])
    images = _images(2)
    out = predictor(images, torch.tensor([1, 2]))
    with torch.no_grad():
        assert torch.allclose(out, net(images, mode_tensor(torch.tensor([1, 2]), 3)), atol=1e-5)
    action = predictor.as_policy()(images[1].numpy(), 2)
    assert isinstance(action, np.ndarray) and action.shape == (20,)
    assert np.allclose(action, out[1].numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="mode index"):
        predictor(images, torch.tensor([0, 3]))
