"""Fine-tuning (DAgger retrains the model that drove): the trainer starts from its weights."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import safetensors.torch
import torch

from multinet.dagger import DaggerError, fine_tune_sources
from multinet.moments import MomentConfig
from multinet.train import TrainConfig, TrainError, train

MOMENTS = MomentConfig(segment_frames=30, val_fraction=0.5)


@pytest.fixture
def runs(make_run: Callable[..., Path]) -> list[str]:
    i = np.arange(60)
    return [str(make_run(n=60, name=f"run{r}.h5", behavioral=(i // 5 + r) % 3,
                         steer=0.5 + 0.3 * np.sin(i / 7.0 + r), motor=0.6 + 0 * i))
            for r in range(2)]


def _config(runs: list[str], models: Path, **kw: object) -> TrainConfig:
    base = dict(runs=tuple(runs), models_dir=str(models), epochs=1, batch_size=6,
                moments_per_epoch=6, moments=MOMENTS, threads=1, seed=3, val_batch_size=64)
    return TrainConfig(**{**base, **kw})  # type: ignore[arg-type]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    """The learned weights (batch norm's running statistics move in training whatever the lr)."""
    return {k: v for k, v in safetensors.torch.load_file(str(path)).items()
            if "running_" not in k and "num_batches" not in k}


def _distance(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    return max(float((a[k].float() - b[k].float()).abs().max()) for k in a)


def test_a_fine_tuning_starts_from_the_model_and_a_fresh_one_does_not(
        runs: list[str], tmp_path: Path) -> None:
    models = tmp_path / "models"
    train(_config(runs, models, name="base", seed=1, lr=0.5))
    sources = fine_tune_sources(models, "base", "multinet", ("direct", "follow", "furtive"))
    assert sources == (str(models / "base.safetensors"),)
    # a step this small leaves the weights where they started: the base model's, or a new init
    train(_config(runs, models, name="tuned", lr=1e-9, init_from=sources))
    train(_config(runs, models, name="fresh", lr=1e-9))
    base = _weights(models / "base.safetensors")
    assert _distance(_weights(models / "tuned.safetensors"), base) < 1e-4
    assert _distance(_weights(models / "fresh.safetensors"), base) > 1e-2


def test_fine_tuning_keeps_the_kind_and_modes(runs: list[str], tmp_path: Path) -> None:
    models = tmp_path / "models"
    train(_config(runs, models, name="base"))
    with pytest.raises(DaggerError, match="fine-tuning keeps both"):
        fine_tune_sources(models, "base", "mtl", ("direct", "follow", "furtive"))
    with pytest.raises(DaggerError, match="no usable model named 'nope'"):
        fine_tune_sources(models, "nope", "multinet", ("direct",))
    with pytest.raises(TrainError, match="over direct, follow, furtive"):
        train(_config(runs, models, name="x", mode_names=("direct", "follow"),
                      init_from=(str(models / "base.safetensors"),)))


def test_an_mtl_model_is_fine_tuned_network_by_network(runs: list[str], tmp_path: Path) -> None:
    models = tmp_path / "models"
    train(_config(runs, models, kind="mtl", name="m"))
    modes = ("direct", "follow", "furtive")
    sources = fine_tune_sources(models, "m", "mtl", modes)
    assert [Path(s).name for s in sources] == [f"m-{m}.safetensors" for m in modes]
    train(_config(runs, models, kind="mtl", name="m2", lr=1e-9, init_from=sources))
    for m in modes:
        assert _distance(_weights(models / f"m2-{m}.safetensors"),
                         _weights(models / f"m-{m}.safetensors")) < 1e-4


def test_the_train_command_refuses_a_model_it_cannot_fine_tune_in_one_line(
        runs: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from viewer.cli import main

    workspace = Path(runs[0]).parent
    (workspace / "models").mkdir(exist_ok=True)
    assert main(["train", str(workspace), "--fine-tune", "nope", "--epochs", "1"]) == 2
    err = capsys.readouterr().err
    assert "no usable model named 'nope' to fine-tune" in err and err.count("\n") == 1, err
