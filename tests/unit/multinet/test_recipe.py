"""The chosen recipe (AdamW + warm-up/cosine + z-scored targets) learns a tiny simulated task.

Real runs from the simulator, the real trainer and checkpoints: a tiny training must beat
each mode's constant (its training-split mean) by a margin on the validation split, and the
saved checkpoint records the recipe and predicts in [0, 1] units (the z-score is undone).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from multinet.checkpoints import list_models, load_predictor, read_meta
from multinet.learning_curves import constant_loss
from multinet.moments import MomentConfig, MomentDataset
from multinet.sim import World, drive_expert
from multinet.train import TrainConfig, train

MARGIN = 0.75  # val loss / constant, every mode (measured 0.46 / 0.39 / 0.24 at 1600 samples)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, ...]:
    out = tmp_path_factory.mktemp("tiny")
    paths = []
    for i, mode in enumerate((0, 1, 2)):
        for j in range(2):
            p = out / f"r{mode}{j}.h5"
            drive_expert(World.generate(10 + 3 * j + mode, "day"), mode, seconds=40,
                         out_path=p, seed=i * 10 + j, jpeg_quality=60)
            paths.append(str(p))
    return tuple(paths)


@pytest.mark.timeout(1800)  # ~60 s CPU on 2 free cores; the shared machine is many times slower
def test_the_recipe_beats_every_modes_constant_and_predicts_in_steer_units(
    runs: tuple[str, ...], tmp_path: Path
) -> None:
    config = TrainConfig(
        runs=runs, moments=MomentConfig(segment_frames=60, val_fraction=0.2),
        models_dir=str(tmp_path), name="tiny", batch_size=32, threads=1, seed=0,
        optimizer="adamw", lr=1e-3, schedule="cosine", target_scaling="zscore",
        output_init="mean", epochs=4, moments_per_epoch=400, keep_state=False)
    result = train(config)
    constant = constant_loss(config)
    per_mode = result.history[-1]["val_loss_per_mode"]
    ratios = {m: per_mode[m] / constant[m] for m in config.mode_names}
    assert all(r < MARGIN for r in ratios.values()), ratios

    meta = read_meta(tmp_path / "tiny.safetensors")
    assert (meta["optimizer"], meta["schedule"], meta["target_scaling"]) == \
        ("adamw", "cosine", "zscore")
    assert meta["config"]["target_scaling"] == "zscore"
    predictor = load_predictor(next(m for m in list_models(tmp_path) if m.name == "tiny"))
    val = MomentDataset([Path(r) for r in runs], config.moments, split="val")
    batch = val.batch(list(range(0, len(val), max(1, len(val) // 64))))
    out = predictor(batch["images"], batch["mode_index"])  # the one prediction path
    truth = batch["targets"]
    # in steer/motor units: near the targets, not z-scores (whose spread would be ~1)
    assert float((out - truth).abs().mean()) < 0.05
    assert float(out.std(0).max()) < 0.2
    assert torch.isfinite(out).all()


def test_cosine_warms_up_then_decays_to_zero_and_adadelta_stays_constant() -> None:
    from multinet.train import lr_factor

    cosine = TrainConfig(optimizer="adamw", schedule="cosine", warmup_fraction=0.1, save=False)
    factors = [lr_factor(cosine, s, 100) for s in range(100)]
    assert factors[0] == pytest.approx(0.1) and factors[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(factors[9:], factors[10:], strict=False))
    assert factors[-1] < 0.01
    assert lr_factor(TrainConfig(save=False), 57, 100) == 1.0


def test_recipe_fields_are_checked_and_the_papers_recipe_keys_resume_as_before() -> None:
    with pytest.raises(ValueError, match="optimizer"):
        TrainConfig(optimizer="sgd", save=False)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="target_scaling"):
        TrainConfig(target_scaling="minmax", save=False)  # type: ignore[arg-type]
    key = TrainConfig(save=False).resume_key()
    assert "optimizer" not in key and "target_scaling" not in key  # states written before
    assert TrainConfig(optimizer="adamw", save=False).resume_key()["optimizer"] == "adamw"


class Interrupted(Exception):
    """Raised from the event callback: the training stops there, as if killed."""


def test_adamw_cosine_zscore_resumes_to_the_same_weights(make_run, tmp_path: Path) -> None:
    import numpy as np
    import safetensors.torch

    i = np.arange(60)
    runs = tuple(str(make_run(n=60, name=f"run{r}.h5", behavioral=(i // 5 + r) % 3,
                              steer=0.5 + 0.3 * np.sin(i / 7.0 + r),
                              motor=0.55 + 0.1 * ((i // 5 + r) % 3))) for r in range(2))

    def config(folder: str) -> TrainConfig:
        return TrainConfig(runs=runs, models_dir=str(tmp_path / folder), epochs=2, batch_size=6,
                           moments_per_epoch=24, save_every_steps=2, threads=1, seed=3,
                           moments=MomentConfig(segment_frames=30, val_fraction=0.5),
                           optimizer="adamw", schedule="cosine", warmup_fraction=0.25,
                           target_scaling="zscore", output_init="mean")

    train(config("a"))

    def stop(event: dict) -> None:
        if event["type"] == "step" and event["epoch"] == 1 and event["step"] == 3:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(config("b"), stop)
    events: list[dict] = []
    train(config("b"), events.append)
    assert events[0]["resumed"] and (events[0]["epoch"], events[0]["step"]) == (1, 2)
    a = safetensors.torch.load_file(tmp_path / "a" / "multinet.safetensors")
    b = safetensors.torch.load_file(tmp_path / "b" / "multinet.safetensors")
    assert "head.target_std" in a and a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)

    # DAgger fine-tunes the model that drove with the paper's flags: it keeps its z-score
    tuned = replace(config("c"), epochs=1, optimizer="adadelta", schedule="constant",
                    target_scaling="none", lr=0.1,
                    init_from=(str(tmp_path / "a" / "multinet.safetensors"),))
    train(tuned)
    c = safetensors.torch.load_file(tmp_path / "c" / "multinet.safetensors")
    assert torch.equal(c["head.target_std"], a["head.target_std"])
