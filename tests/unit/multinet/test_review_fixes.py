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
