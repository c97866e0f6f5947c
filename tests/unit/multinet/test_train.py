"""The trainer on tiny real runs: losses, events, checkpoints, kill + resume, 2-process gloo."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import safetensors.torch
import torch

from multinet.checkpoints import list_models, load_predictor, read_meta
from multinet.evaluate import evaluate_model
from multinet.moments import MomentConfig, MomentDataset
from multinet.train import TrainConfig, TrainError, train

TINY_MOMENTS = MomentConfig(segment_frames=30, val_fraction=0.5)  # per run: 1 of 2 segments


@pytest.fixture
def tiny_runs(make_run: Callable[..., Path], tmp_path: Path) -> list[str]:
    """Two 60-frame runs; modes change every 5 frames, so every split segment holds all three."""
    runs = []
    for r in range(2):
        i = np.arange(60)
        runs.append(str(make_run(
            n=60, name=f"run{r}.h5", behavioral=(i // 5 + r) % 3,
            steer=0.5 + 0.3 * np.sin(i / 7.0 + r), motor=0.55 + 0.1 * ((i // 5 + r) % 3),
        )))
    return runs


def _config(runs: list[str], folder: Path, **kw: object) -> TrainConfig:
    base = dict(runs=tuple(runs), models_dir=str(folder), epochs=1, batch_size=6,
                moments_per_epoch=12, moments=TINY_MOMENTS, threads=1, seed=3,
                val_batch_size=64)
    return TrainConfig(**{**base, **kw})  # type: ignore[arg-type]


def test_multinet_trains_saves_and_emits_json_events(tiny_runs: list[str], tmp_path: Path) -> None:
    events: list[dict] = []
    result = train(_config(tiny_runs, tmp_path / "models", epochs=2), events.append)
    json.dumps(events)  # every event is JSON-able, as the server streams them
    kinds = [e["type"] for e in events]
    assert kinds[0] == "start" and kinds[-1] == "done"
    assert kinds.count("step") == 2 * 2 and kinds.count("epoch") == 2
    last = result.history[-1]
    assert set(last["val_loss_per_mode"]) == {"direct", "follow", "furtive"}
    assert all(v is not None and v >= 0 for v in last["val_loss_per_mode"].values())
    meta = read_meta(tmp_path / "models" / "multinet.safetensors")
    assert meta["kind"] == "multinet" and meta["epoch"] == 2 and meta["seed"] == 3
    assert meta["split_fingerprint"] and meta["metrics"]["epoch"] == 2
    assert meta["train_config"]["batch_size"] == 6


def test_mtl_trains_one_net_per_mode_listed_as_one_model(
    tiny_runs: list[str], tmp_path: Path
) -> None:
    models = tmp_path / "models"
    result = train(_config(tiny_runs, models, kind="mtl", name="mtl-tiny"))
    assert [p.name for p in result.paths] == [
        f"mtl-tiny-{m}.safetensors" for m in ("direct", "follow", "furtive")]
    (info,) = list_models(models)
    assert (info.name, info.kind) == ("mtl-tiny", "mtl")
    predictor = load_predictor(info)
    assert predictor(torch.zeros(2, 12, 94, 168), torch.tensor([0, 2])).shape == (2, 20)
    assert set(result.history[-1]["train_loss_per_mode"]) == {"direct", "follow", "furtive"}


def test_each_network_sees_the_same_number_of_moments(tiny_runs: list[str], tmp_path: Path) -> None:
    steps: dict[str, int] = {}

    def count(e: dict) -> None:
        if e["type"] == "step":
            steps[e["member"]] = steps.get(e["member"], 0) + 1

    train(_config(tiny_runs, tmp_path, kind="mtl", save=False, models_dir=None), count)
    train(_config(tiny_runs, tmp_path, kind="branched", save=False, models_dir=None), count)
    assert steps == {"mtl-direct": 2, "mtl-follow": 2, "mtl-furtive": 2, "branched": 2}


def test_seeded_runs_repeat_exactly(tiny_runs: list[str], tmp_path: Path) -> None:
    a = train(_config(tiny_runs, tmp_path, save=False, models_dir=None))
    b = train(_config(tiny_runs, tmp_path, save=False, models_dir=None))
    c = train(_config(tiny_runs, tmp_path, save=False, models_dir=None, seed=4))
    sa, sb, sc = (r.nets[0].state_dict() for r in (a, b, c))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not torch.equal(sa["conv1.conv.weight"], sc["conv1.conv.weight"])


KILLER = """
import json, os, signal, sys
from multinet.train import TrainConfig, train
config = TrainConfig.from_dict(json.loads(sys.argv[1]))
def on_event(e):
    if e["type"] == "state" and e["epoch"] == 1:  # a mid-epoch save of the 2nd epoch is on disk
        os.kill(os.getpid(), signal.SIGKILL)
train(config, on_event)
"""


def test_killed_mid_epoch_resumes_to_the_same_state(tiny_runs: list[str], tmp_path: Path) -> None:
    kw = dict(epochs=2, moments_per_epoch=24, save_every_steps=2)  # 4 steps an epoch
    straight = train(_config(tiny_runs, tmp_path / "a", **kw))
    config = _config(tiny_runs, tmp_path / "b", **kw)
    proc = subprocess.run([sys.executable, "-c", KILLER, json.dumps(config.to_dict())],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr  # SIGKILL: no cleanup ran
    assert read_meta(tmp_path / "b" / "multinet.safetensors")["epoch"] == 1
    events: list[dict] = []
    resumed = train(config, events.append)
    assert events[0]["resumed"] and (events[0]["epoch"], events[0]["step"]) == (1, 2)
    assert [r["epoch"] for r in events[0]["history"]] == [1]  # the epochs done before the kill
    assert sum(e["type"] == "step" for e in events) == 2  # only the steps not yet done
    a = safetensors.torch.load_file(tmp_path / "a" / "multinet.safetensors")
    b = safetensors.torch.load_file(tmp_path / "b" / "multinet.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    for x, y in zip(straight.history, resumed.history, strict=True):
        assert x["train_loss"] == pytest.approx(y["train_loss"], rel=1e-9)
        assert x["val_loss_per_mode"] == y["val_loss_per_mode"]


def test_resume_refuses_a_state_from_other_settings(tiny_runs: list[str], tmp_path: Path) -> None:
    train(_config(tiny_runs, tmp_path))
    with pytest.raises(TrainError, match="different training"):
        train(_config(tiny_runs, tmp_path, seed=9, epochs=2))
    train(_config(tiny_runs, tmp_path, seed=9, epochs=1, resume=False))  # --fresh works


def test_the_learning_rate_is_adadeltas_and_must_be_positive(tiny_runs: list[str],
                                                              tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="lr must be > 0, got 0"):
        _config(tiny_runs, tmp_path, lr=0.0)
    small = train(_config(tiny_runs, tmp_path, lr=0.1))
    assert read_meta(small.paths[0])["train_config"]["lr"] == 0.1
    paper = train(_config(tiny_runs, tmp_path, save=False, models_dir=None, lr=1.0))
    init = train(_config(tiny_runs, tmp_path, save=False, models_dir=None, lr=1e-9))
    w0, w_small, w_paper = (r.nets[0].head.fc2.weight.detach() for r in (init, small, paper))
    # Adadelta's step is lr x sqrt(E[dx^2] + eps) / sqrt(E[g^2] + eps) x g: lr scales it
    assert 0 < float((w_small - w0).abs().sum()) < float((w_paper - w0).abs().sum())


def test_output_init_mean_starts_each_net_at_its_training_targets_mean(
    tiny_runs: list[str], tmp_path: Path
) -> None:
    config = _config(tiny_runs, tmp_path, save=False, models_dir=None, kind="mtl", lr=1e-12,
                     output_init="mean")
    result = train(config)
    targets = MomentDataset(tiny_runs, TINY_MOMENTS, split="train")
    for mode, net in enumerate(result.nets):
        want = targets.targets(np.flatnonzero(targets.behavioral == mode)).mean(0)  # (20,)
        fc2 = net.head.fc2
        assert float(fc2.weight.abs().max()) < 1e-6
        np.testing.assert_allclose(fc2.bias.detach().numpy(), want, atol=1e-5)
    assert not np.allclose(result.nets[0].head.fc2.bias.detach(), result.nets[2].head.fc2.bias
                           .detach())  # each MTL member its own mode's mean
    with pytest.raises(ValueError, match="output_init"):
        _config(tiny_runs, tmp_path, output_init="zeros")


def test_a_mode_without_moments_is_a_clear_error(make_run: Callable[..., Path],
                                                  tmp_path: Path) -> None:
    run = str(make_run(n=60, behavioral=np.zeros(60, int)))  # direct only
    with pytest.raises(TrainError, match="'follow'"):
        train(_config([run], tmp_path, kind="mtl"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_process_gloo_run_keeps_replicas_identical(tiny_runs: list[str],
                                                       tmp_path: Path) -> None:
    config = _config(tiny_runs, tmp_path / "models", batch_size=6, moments_per_epoch=12)
    path = tmp_path / "config.json"
    path.write_text(json.dumps(config.to_dict()))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc-per-node", "2",
         "--master-addr", "127.0.0.1", "--master-port", str(_free_port()),
         "-m", "multinet.train", str(path)],
        capture_output=True, text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    digests = dict(re.findall(r"rank (\d)/2 done: parameter digest (\w+)", proc.stdout))
    assert set(digests) == {"0", "1"} and digests["0"] == digests["1"]
    starts = [json.loads(line) for line in proc.stdout.splitlines() if '"start"' in line]
    assert len(starts) == 1 and starts[0]["world_size"] == 2  # only rank 0 reports
    meta = read_meta(tmp_path / "models" / "multinet.safetensors")
    assert meta["epoch"] == 1
    # each rank validated half the moments; their sums, reduced, are evaluate's loss
    _assert_same_losses(meta["metrics"], _evaluated(tmp_path / "models", tiny_runs))


def _evaluated(models: Path, runs: list[str]) -> dict:
    """`multinet-view evaluate`'s numbers for the one model in `models`: the val_* keys."""
    (info,) = list_models(models)
    result = evaluate_model(info, [Path(r) for r in runs])
    return {k: v for k, v in result.items() if k.startswith("val_")}


def _assert_same_losses(reported: dict, evaluated: dict) -> None:
    assert {k for k in reported if k.startswith("val_")} == set(evaluated)
    for key, want in evaluated.items():
        if isinstance(want, dict):
            assert reported[key].keys() == want.keys(), key
            for mode, v in want.items():
                assert reported[key][mode] == (None if v is None else pytest.approx(v, rel=1e-6))
        else:
            assert reported[key] == pytest.approx(want, rel=1e-6), key


@pytest.mark.parametrize("kind", ["multinet", "mtl"])
def test_the_trainers_validation_loss_is_evaluates(kind: str, tiny_runs: list[str],
                                                   tmp_path: Path) -> None:
    """One validation loss: the last epoch's record equals `evaluate` of its checkpoint."""
    models = tmp_path / "models"
    result = train(_config(tiny_runs, models, kind=kind, val_batch_size=5))
    evaluated = _evaluated(models, tiny_runs)
    assert sum(evaluated["val_count"].values()) > 10
    _assert_same_losses(result.history[-1], evaluated)


def test_keep_best_holds_each_networks_lowest_validation_epoch(tiny_runs: list[str],
                                                               tmp_path: Path) -> None:
    """keep=best: each MTL network's checkpoint is the epoch its own mode validated lowest,
    and `evaluate` of the kept networks gives those epochs' losses."""
    models = tmp_path / "models"
    result = train(_config(tiny_runs, models, kind="mtl", epochs=5, keep="best", lr=3.0))
    per_mode = [r["val_loss_per_mode"] for r in result.history]
    kept = {}
    for mode in ("direct", "follow", "furtive"):
        losses = [p[mode] for p in per_mode]
        meta = read_meta(models / f"mtl-{mode}.safetensors")
        kept[mode] = meta["epoch"]
        assert meta["epoch"] == 1 + int(np.argmin(losses)), (mode, losses)
        assert meta["keep"] == "best" and len(meta["history"]) == meta["epoch"]
    assert any(e < 5 for e in kept.values()), kept  # this seed over-fits some mode early
    evaluated = _evaluated(models, tiny_runs)["val_loss_per_mode"]
    for mode, epoch in kept.items():
        assert evaluated[mode] == pytest.approx(per_mode[epoch - 1][mode], rel=1e-6)


def test_keep_last_writes_every_epoch(tiny_runs: list[str], tmp_path: Path) -> None:
    models = tmp_path / "models"
    train(_config(tiny_runs, models, kind="mtl", epochs=3, lr=3.0))
    assert {read_meta(models / f"mtl-{m}.safetensors")["epoch"]
            for m in ("direct", "follow", "furtive")} == {3}
