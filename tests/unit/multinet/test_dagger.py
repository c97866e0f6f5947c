"""DAgger on a tiny world: a bad model's corrections become training runs, a new model is
trained on the merged dataset, and every iteration's dataset and model are kept and named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import list_models, save_checkpoint
from multinet.closed_loop import DriveConfig, data_runs
from multinet.dagger import DaggerConfig, DaggerError, read_manifest, run_dagger
from multinet.modes import OperationMode
from multinet.moments import MomentConfig, MomentDataset
from multinet.nets import NetConfig, build_net
from multinet.runs import Run
from multinet.sim import World, drive_expert
from multinet.train import TrainConfig

MODES = ("direct",)


def _workspace(tmp_path: Path) -> Path:
    """A recorded expert run and a model that steers hard left at speed (it will be corrected)."""
    ws = tmp_path / "ws"
    drive_expert(World.generate(0), 0, seconds=8.0, out_path=ws / "runs" / "expert.h5", seed=1)
    net = build_net(NetConfig(kind="multinet", mode_names=MODES)).eval()
    with torch.no_grad():
        net.head.fc2.weight.zero_()
        net.head.fc2.bias[:10], net.head.fc2.bias[10:] = 0.0, 0.75
    save_checkpoint(ws / "models" / "left.safetensors", net,
                    {"kind": "multinet", "modes": list(MODES), "epoch": 1})
    return ws


def _config(**kw: object) -> DaggerConfig:
    training = TrainConfig(save=False, kind="multinet", mode_names=MODES, epochs=1,
                           batch_size=8, moments_per_epoch=16, threads=1,
                           moments=MomentConfig(segment_frames=60))
    drive = DriveConfig(modes=MODES, routes=1, distance_m=None, seconds=4.0)
    return DaggerConfig(**{"name": "t", "iterations": 1, "drive": drive, "training": training,
                           "start_model": "left", **kw})


def test_an_iteration_adds_correctional_runs_and_a_new_model(tmp_path: Path) -> None:
    ws = _workspace(tmp_path)
    events: list[dict] = []
    its = run_dagger(ws, _config(), events.append)
    assert [it.index for it in its] == [0, 1] and [it.model for it in its] == ["left", "t-it1"]
    first, second = its
    assert first.autonomy is not None and first.autonomy < 100  # the safety driver stepped in
    assert first.added_runs == [] and second.added_runs  # it0's drives feed it1's dataset
    assert second.added_moments > 0
    # the datasets are kept: it1 = it0 + the corrected drives
    d0 = read_manifest(ws, ws / first.dataset)
    d1 = read_manifest(ws, ws / second.dataset)
    assert d0 == [ws / "runs" / "expert.h5"] and d1 == d0 + [ws / p for p in second.added_runs]
    assert json.loads((ws / second.dataset).read_text())["name"] == "t-it1"
    with Run(d1[1]) as run:
        assert np.count_nonzero(run.operation == OperationMode.CORRECTIONAL) > 0
        assert np.count_nonzero(run.operation == OperationMode.AUTONOMOUS) > 0
    # of a drive, only its corrections are training moments
    moments = MomentDataset(d1[1:], MomentConfig(segment_frames=60))
    assert len(moments) == second.added_moments
    assert set(moments.operation.tolist()) == {int(OperationMode.CORRECTIONAL)}
    # the new model exists, was trained on the merged data, and drove its own drives
    (info,) = [m for m in list_models(ws / "models") if m.name == "t-it1"]
    runs = info.meta["train_config"]["runs"]
    assert runs == [str(p) for p in d1]
    assert list((ws / second.drives).glob("*.h5"))
    assert data_runs(ws) == [ws / "runs" / "expert.h5"]  # drives are not recorded data
    kinds = {(e["type"], e.get("stage")) for e in events}
    assert {("drive", "drive"), ("epoch", "train"), ("iteration", None)} <= kinds
    with pytest.raises(DaggerError, match="exists"):
        run_dagger(ws, _config())


def test_bad_requests(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="iterations"):
        _config(iterations=0)
    with pytest.raises(ValueError, match="plain file name"):
        _config(name="a/b")
    ws = _workspace(tmp_path)
    with pytest.raises(DaggerError, match="no model named 'nope'"):
        run_dagger(ws, _config(start_model="nope", name="u"))
    assert not (ws / "results").exists()  # refused before anything was written
