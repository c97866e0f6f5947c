"""The GPU path (issue 18, part 4): run where CUDA is present, skipped on CPU-only machines.

`pytest -m gpu` on a GPU machine runs these; CPU CI skips them, saying why.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import pytest
import torch

from multinet.checkpoints import Predictor
from multinet.modes import BEHAVIORAL_NAMES
from multinet.nets import NetConfig, build_net, mode_tensor
from multinet.train import Member, ModeMap, TrainConfig, train_step

pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device: the GPU path "
                       "is exercised only where one is present"),
]
MODES = list(BEHAVIORAL_NAMES)


def _batch(b: int = 8) -> dict:
    g = torch.Generator().manual_seed(0)
    index = torch.arange(b) % 3
    return {"images": torch.rand(b, 12, 94, 168, generator=g) - 0.5, "mode_index": index,
            "mode": mode_tensor(index, 3), "targets": torch.rand(b, 20, generator=g)}


def test_the_predictor_on_cuda_is_the_cpu_predictor() -> None:
    torch.manual_seed(0)
    net = build_net(NetConfig())
    cpu = Predictor("m", "multinet", {0: copy.deepcopy(net)}, MODES, "cpu")
    gpu = Predictor("m", "multinet", {0: copy.deepcopy(net)}, MODES, "cuda")  # moved in place
    batch = _batch()
    ours = gpu(batch["images"], batch["mode_index"])
    assert ours.device.type == "cpu"  # handed back on the CPU, as the server expects
    torch.testing.assert_close(ours, cpu(batch["images"], batch["mode_index"]),
                               atol=2e-3, rtol=0)  # TF32 convolutions


@pytest.mark.parametrize("amp", ["off", "bf16"])
def test_a_training_step_on_cuda_with_and_without_bf16_autocast(amp: str) -> None:
    device = torch.device("cuda")
    torch.manual_seed(0)
    net = build_net(NetConfig()).to(device).to(memory_format=torch.channels_last)
    member = Member("gpu", None, net, torch.optim.Adadelta(net.parameters()), [])
    config = replace(TrainConfig(save=False, device="cuda"), amp=amp)
    losses = [train_step(member, _batch(), device, config, ModeMap(BEHAVIORAL_NAMES))
              for _ in range(5)]
    assert all(torch.isfinite(torch.tensor(losses)))
    assert losses[-1] < losses[0]  # the same batch five times: it learns it
