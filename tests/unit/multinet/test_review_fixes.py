"""Review fixes: untrusted checkpoint configs, label sidecars, DAgger folders and resume states
are refused with a clear error, never allocated, crashed on or followed out of the workspace."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import safetensors.torch
import torch

from multinet.checkpoints import CheckpointError, list_models, read_meta
from multinet.nets import NetConfig

CONFIG = NetConfig().to_dict()


def _write(path: Path, meta: dict) -> Path:
    text = json.dumps(meta)
    path.write_bytes(safetensors.torch.save({"w": torch.zeros(2)}, metadata={"multinet": text}))
    return path


@pytest.mark.parametrize(("config", "reason"), [
    ({**CONFIG, "fc_width": 10**6}, "fc_width must be a whole number from 1 to 2048"),
    ({**CONFIG, "conv1_channels": 385}, "conv1_channels"),
    ({**CONFIG, "conv2_channels": 0}, "conv2_channels"),
    ({**CONFIG, "fc_width": 512.0}, "fc_width"),
    ({**CONFIG, "outputs": True}, "outputs"),
    ({**CONFIG, "mode_names": 5}, "mode_names must be a list"),
    ({**CONFIG, "mode_names": ["direct", "direct"]}, "repeat a name"),
    ({**CONFIG, "input_shape": [12, 9400, 16800]}, "input_shape must be"),
    ({**CONFIG, "kind": "branched"}, "config kind 'branched' is not the metadata's 'multinet'"),
], ids=["fc-huge", "conv1-over", "conv2-zero", "fc-float", "outputs-bool", "modes-five",
        "modes-repeat", "input-huge", "kind-mismatch"])
def test_a_hostile_config_is_a_checkpoint_error_never_allocated(
        tmp_path: Path, config: dict, reason: str) -> None:
    path = _write(tmp_path / "bad.safetensors",
                  {"kind": "multinet", "modes": ["direct", "follow", "furtive"], "config": config})
    t0 = time.perf_counter()
    with pytest.raises(CheckpointError, match=reason):
        read_meta(path)
    [info] = list_models(tmp_path)
    assert info.kind == "unknown" and reason.split()[0] in info.error
    assert time.perf_counter() - t0 < 1.0
