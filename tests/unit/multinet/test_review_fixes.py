"""Review fixes: untrusted checkpoint configs, label sidecars, DAgger folders and resume states
are refused with a clear error, never allocated, crashed on or followed out of the workspace."""

from __future__ import annotations

import json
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
    with pytest.raises(CheckpointError, match=reason):  # how fast: benchmarks/refusal_bench.py
        read_meta(path)
    [info] = list_models(tmp_path)
    assert info.kind == "unknown" and reason.split()[0] in info.error


@pytest.mark.parametrize("edit", [{"start": "0"}, {"stop": 1.5}, {"start": True},
                                  {"mode": None}, {"made_on": "0"}, {"at": 5}],
                         ids=["start-str", "stop-float", "start-bool", "mode-null",
                              "made-on-str", "at-int"])
def test_a_sidecar_edit_of_the_wrong_type_is_a_label_format_error(make_run, edit: dict) -> None:
    from multinet.labels import LabelFormatError, apply_edit, effective_behavioral, labels_path
    from multinet.runs import Run

    path = make_run(n=5)
    with Run(path) as run:
        apply_edit(run, 0, 2, 1, version=0)
        data = json.loads(labels_path(path).read_text())
        data["edits"][0].update(edit)
        labels_path(path).write_text(json.dumps(data))
        with pytest.raises(LabelFormatError, match="malformed labels file"):
            effective_behavioral(run)


def test_a_folded_base_of_the_wrong_type_is_a_label_format_error(make_run) -> None:
    from multinet.labels import LabelFormatError, apply_edit, effective_behavioral, labels_path
    from multinet.runs import Run

    path = make_run(n=5)
    with Run(path) as run:
        apply_edit(run, 0, 2, 1, version=0)
        data = json.loads(labels_path(path).read_text())
        data |= {"format_version": 2, "folded": 1, "base": [[0, 1.5, 1]]}
        labels_path(path).write_text(json.dumps(data))
        with pytest.raises(LabelFormatError, match="malformed labels file"):
            effective_behavioral(run)


def test_undo_past_a_fold_says_how_far_undo_reaches(make_run) -> None:
    from multinet.labels import UNDO_DEPTH, apply_edit, labels_path, undo_edit
    from multinet.runs import Run

    path = make_run(n=5)
    with Run(path) as run:
        apply_edit(run, 0, 2, 1, version=0)
        data = json.loads(labels_path(path).read_text())
        data |= {"format_version": 2, "folded": 1, "base": [[0, 2, 1]], "edits": []}
        labels_path(path).write_text(json.dumps(data))
        with pytest.raises(ValueError, match=f"reaches back {UNDO_DEPTH} to {2 * UNDO_DEPTH} "):
            undo_edit(run, version=1)


def test_a_killed_session_never_removes_drives_outside_the_workspace(tmp_path: Path) -> None:
    from multinet.dagger import SESSION_MARK, DaggerConfig, DaggerError, dagger_session

    ws, outside = tmp_path / "ws", tmp_path / "outside"
    (outside / "s").mkdir(parents=True)
    (outside / "s" / "precious.txt").write_text("keep me")
    (ws / "models").mkdir(parents=True)
    (ws / "runs").mkdir()
    (ws / "runs" / "dagger").symlink_to(outside, target_is_directory=True)
    (ws / "results" / "dagger-s").mkdir(parents=True)
    (ws / "results" / "dagger-s" / SESSION_MARK).write_text(json.dumps({"state": "running"}))
    with pytest.raises(DaggerError, match="leads out of the workspace") as e:
        with dagger_session(ws, DaggerConfig(name="s")):
            pass
    assert "\n" not in str(e.value)
    assert (outside / "s" / "precious.txt").read_text() == "keep me"


def _tiny_runs(make_run) -> list[str]:
    import numpy as np

    i = np.arange(60)
    return [str(make_run(n=60, name=f"run{r}.h5", behavioral=(i // 5 + r) % 3,
                         steer=0.5 + 0.3 * np.sin(i / 7.0 + r), motor=0.6 + 0 * i))
            for r in range(2)]


def _train_config(runs: list[str], models: Path, **kw: object):  # noqa: ANN202
    from multinet.moments import MomentConfig
    from multinet.train import TrainConfig

    base = dict(runs=tuple(runs), models_dir=str(models), epochs=1, batch_size=6,
                moments_per_epoch=6, moments=MomentConfig(segment_frames=30, val_fraction=0.5),
                threads=1, seed=3, val_batch_size=64)
    return TrainConfig(**{**base, **kw})  # type: ignore[arg-type]


def test_fine_tuning_from_a_net_of_other_channel_counts_is_one_train_error(
        make_run, tmp_path: Path) -> None:
    from multinet.checkpoints import save_checkpoint
    from multinet.nets import build_net
    from multinet.train import TrainError, train

    runs = _tiny_runs(make_run)
    other = tmp_path / "narrow.safetensors"
    save_checkpoint(other, build_net(NetConfig(conv1_channels=64)),
                    {"kind": "multinet", "modes": ["direct", "follow", "furtive"]})
    with pytest.raises(TrainError, match="conv1_channels 64 \\(not 96\\)") as e:
        train(_train_config(runs, tmp_path / "models", name="x", init_from=(str(other),)))
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("damage", ["tensor", "list", "model-tensor"])
def test_a_resume_state_with_a_damaged_member_is_one_train_error(
        make_run, tmp_path: Path, damage: str) -> None:
    from multinet.train import TrainError, train

    runs, models = _tiny_runs(make_run), tmp_path / "models"
    train(_train_config(runs, models, name="r"))
    [path] = models.glob("*.state.pt")
    state = torch.load(path, weights_only=True)
    [label] = state["members"]
    state["members"][label] = {"tensor": torch.zeros(3), "list": [1, 2],
                               "model-tensor": {"model": torch.zeros(3), "optim": {}}}[damage]
    torch.save(state, path)
    with pytest.raises(TrainError, match="the training state's 'members' is damaged") as e:
        train(_train_config(runs, models, name="r"))
    assert "\n" not in str(e.value)
