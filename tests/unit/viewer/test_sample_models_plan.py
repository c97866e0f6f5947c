"""`multinet-view sample-models`: the training set's plan and bad flags (the long run is the
lead's; its resume is the trainer's and the run writer's, tested where they live)."""

from __future__ import annotations

from pathlib import Path

from viewer.cli import main
from viewer.commands import sample, sample_models


def test_the_plan_spreads_modes_worlds_and_conditions_and_switches_modes() -> None:
    runs = sample_models.plan(60, seed=0)
    assert len(runs) == 60
    assert len({world for _, world, *_ in runs}) == 60  # every run its own world
    assert {mode for _, _, mode, _, _ in runs} == {"direct", "follow", "furtive"}
    assert len({cond for *_, cond, _ in runs}) == 9
    switching = [then for *_, then in runs if then]
    assert len(switching) == 12 and all(t in sample_models.MODES for t in switching)
    assert len({name for name, *_ in runs}) == 60


def test_the_sample_has_two_runs_that_switch_mode() -> None:
    switching = [r for r in sample.plan(3.6) if r.then]
    assert len(switching) == 2 and all(r.then != r.mode for r in switching)


def test_bad_flags_exit_2_with_one_line(tmp_path: Path, capsys) -> None:
    assert main(["sample-models", str(tmp_path / "x"), "--kinds", "resnet"]) == 2
    assert "--kinds" in capsys.readouterr().err
    assert main(["sample-models", str(tmp_path / "x"), "--minutes", "1"]) == 2
    assert "--minutes" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_ship_writes_int8_weight_copies_of_the_trained_kinds_only(tmp_path: Path) -> None:
    import torch

    from multinet.checkpoints import list_models, read_meta, save_checkpoint
    from multinet.nets import NetConfig, build_net

    models = tmp_path / "models"
    for name, kind in (("multinet-sample", "multinet"), ("branched-sample", "branched")):
        save_checkpoint(models / f"{name}.safetensors", build_net(NetConfig(kind=kind)),
                        {"kind": kind, "epoch": 5}, dtype=torch.float16)
    written = sample_models.ship(models, tmp_path / "shipped", ["multinet"])
    assert [p.name for p in written] == ["multinet-sample.safetensors"]
    meta = read_meta(written[0])
    assert meta["weights"].startswith("int8") and meta["epoch"] == 5
    fp16 = (models / "multinet-sample.safetensors").stat().st_size
    assert written[0].stat().st_size < 0.55 * fp16
    assert [m.name for m in list_models(tmp_path / "shipped")] == ["multinet-sample"]


def test_every_planned_run_name_is_one_the_api_accepts() -> None:
    from viewer.names import NAME_RE

    names = [n for n, *_ in sample_models.plan(60, seed=0)] + [r.name for r in sample.plan(3.6)]
    assert all(NAME_RE.match(n) for n in names), [n for n in names if not NAME_RE.match(n)]
    assert any("-then-" in n for n in names)
