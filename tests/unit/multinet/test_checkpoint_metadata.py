"""Every checkpoint is untrusted: hostile metadata is refused with a reason, within limits, and a
bad checkpoint is listed with its error beside the good ones."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import safetensors.torch
import torch

from multinet.checkpoints import CheckpointError, list_models, load_predictor, read_meta
from multinet.nets import NetConfig, build_net

CONFIG = NetConfig().to_dict()


def _write(path: Path, text: str) -> Path:
    path.write_bytes(safetensors.torch.save({"w": torch.zeros(2)}, metadata={"multinet": text}))
    return path


@pytest.mark.parametrize(("text", "reason"), [
    ("[" * 100_000 + "]" * 100_000, "nested 100000 deep"),
    ('{"a": "' + "x" * (1 << 20) + '"}', "over the limit"),
    ("[1, 2]", "must be a JSON object, not list"),
    ("{not json", "not valid JSON"),
    (json.dumps({"kind": "multinet", "modes": 5, "config": CONFIG}), "'modes' must be a list"),
    (json.dumps({"kind": "multinet", "modes": ["sideways"], "config": CONFIG}), "'modes'"),
    (json.dumps({"kind": "mtl", "modes": ["direct"], "config": CONFIG}), "must name its 'mode'"),
    (json.dumps({"kind": "multinet", "modes": ["direct"]}), "no 'config' object"),
    (json.dumps({"kind": "rocket", "config": CONFIG}), "kind 'rocket'"),
], ids=["deep", "huge", "a-list", "not-json", "modes-five", "unknown-mode", "mtl-no-mode",
        "no-config", "unknown-kind"])
def test_hostile_metadata_is_a_clear_error(tmp_path: Path, text: str, reason: str) -> None:
    path = _write(tmp_path / "bad.safetensors", text)
    with pytest.raises(CheckpointError, match=reason):  # how fast: benchmarks/refusal_bench.py
        read_meta(path)


def test_a_bad_checkpoint_is_listed_with_its_error_beside_good_ones(tmp_path: Path) -> None:
    from multinet.checkpoints import save_checkpoint

    save_checkpoint(tmp_path / "good.safetensors", build_net(NetConfig()), {"kind": "multinet"})
    _write(tmp_path / "deep.safetensors", "[" * 5000 + "]" * 5000)
    (tmp_path / "junk.safetensors").write_bytes(b"not ours")  # not a checkpoint: not listed
    infos = {m.name: m for m in list_models(tmp_path)}
    assert set(infos) == {"good", "deep"}
    assert infos["good"].error is None and infos["good"].modes == ["direct", "follow", "furtive"]
    assert infos["deep"].kind == "unknown" and "nested" in infos["deep"].error
    with pytest.raises(CheckpointError, match="cannot be loaded"):
        load_predictor(infos["deep"])
    load_predictor(infos["good"])
