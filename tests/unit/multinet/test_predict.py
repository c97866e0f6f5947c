"""The one prediction path: mode map, whole-run prediction, alignment and scores, on real runs
and real (untrained, seeded) networks."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import Predictor
from multinet.moment_images import MomentImages
from multinet.moments import MomentConfig, MomentDataset
from multinet.nets import NetConfig, build_net
from multinet.predict import (
    ModeLosses,
    ModeMap,
    ModeMapError,
    PredictionError,
    RunPrediction,
    aligned_frames,
    behavioral_of_run,
    frame_errors,
    frame_split,
    moment_config,
    offsets,
    predict_run,
    run_model_modes,
    run_scores,
    split_moments,
    spread_top,
)
from multinet.runs import Run, RunWriter
from tests.conftest import known_frame


def _predictor(modes: list[str], kind: str = "multinet", seed: int = 0) -> Predictor:
    torch.manual_seed(seed)
    if kind == "mtl":
        nets = {i: build_net(NetConfig(kind="mtl")).eval() for i in range(len(modes))}
    else:
        nets = {0: build_net(NetConfig(kind=kind, mode_names=tuple(modes))).eval()}
    return Predictor(f"{kind}-test", kind, nets, modes)


def test_mode_map_puts_a_follow_frame_at_the_models_own_follow_index() -> None:
    m = ModeMap(["follow", "furtive"], "two-mode")
    direct, follow, furtive = 0, 1, 2  # BehavioralMode
    assert m(np.array([follow, furtive, direct])).tolist() == [0, 1, -1]
    assert m(torch.tensor([furtive, follow])).tolist() == [1, 0]
    assert m.known(np.array([0, 1, 2])).tolist() == [False, True, True]
    with pytest.raises(ModeMapError, match=r"two-mode was not trained on mode 'direct'.*frame 2"):
        m.require(np.array([1, 2, 0, 0]), "run r")
    with pytest.raises(ModeMapError, match="unknown behavioral modes"):
        ModeMap(["follow", "sideways"])


def test_a_runs_own_mode_names_are_mapped_by_name(tmp_path: Path) -> None:
    path = tmp_path / "reordered.h5"
    with RunWriter(path, behavioral_names=("furtive", "follow", "direct"), source="test") as w:
        for i in range(4):
            w.append(known_frame(i, 0), known_frame(i, 1), timestamp=i / 30, steer=0.5,
                     motor=0.6, behavioral=i % 2, operation=0)
    with Run(path) as run:
        own = np.asarray(run.behavioral)  # 0 furtive, 1 follow, ...
        assert behavioral_of_run(run.behavioral_names, own).tolist() == [2, 1, 2, 1]
        modes = run_model_modes(["follow", "furtive"], run.behavioral_names, own)
        assert modes.tolist() == [1, 0, 1, 0]
    with pytest.raises(PredictionError, match="not among"):
        behavioral_of_run(("direct", "sideways"), np.array([1]))


def test_alignment_rule_is_target_frames() -> None:
    assert offsets(1).tolist() == list(range(1, 11))
    assert offsets(3).tolist() == [3 * k for k in range(1, 11)]
    assert aligned_frames(7, 2).tolist() == [7 + 2 * k for k in range(1, 11)]
    assert aligned_frames(np.array([0, 5]), 1).shape == (2, 10)


def test_frame_errors_score_the_10th_value_at_t_plus_10_strides() -> None:
    n, stride = 40, 2
    steer = np.linspace(0.2, 0.8, n).astype(np.float32)
    motor = np.full(n, 0.6, np.float32)
    values = np.full((n, 20), 0.5, np.float32)
    errors = frame_errors(values, steer, motor, stride)  # (N, 2)
    t = 5
    assert errors[t, 0] == pytest.approx((0.5 - steer[t + 20]) ** 2, rel=1e-6)
    assert errors[t, 1] == pytest.approx((0.5 - 0.6) ** 2, rel=1e-6)
    assert np.isnan(errors[0]).all(), "t = 0 has no previous frame: no moment"
    assert np.isnan(errors[n - 20]).all() and not np.isnan(errors[n - 21]).any()


def test_mode_losses_per_mode_and_all() -> None:
    acc = ModeLosses(("direct", "follow", "furtive"))
    acc.add(np.array([[1.0, 3.0], [3.0, 5.0], [2.0, 2.0]]), np.array([0, 0, 2]))
    r = acc.result()
    assert r["direct"] == {"loss": 3.0, "steer": 2.0, "motor": 4.0, "n": 2}
    assert r["follow"] == {"loss": None, "steer": None, "motor": None, "n": 0}
    assert r["all"]["n"] == 3 and r["all"]["loss"] == pytest.approx((6 + 10) / 3 / 2)


def test_spread_top_keeps_moments_apart() -> None:
    score = np.zeros(100)
    score[[10, 11, 12, 50, 70]] = [5, 4, 3, 2, 1]
    top = spread_top(score, np.arange(100), k=3, apart=15)
    assert [f for f, _ in top] == [10, 50, 70]
    assert spread_top(score, np.array([], np.int64)) == []


def test_predict_run_equals_the_predictor_row_by_row(make_run: Callable[..., Path]) -> None:
    behavioral = np.array([1, 1, 2, 2, 1, 2, 1])  # follow / furtive (BehavioralMode)
    path = make_run(n=7, behavioral=behavioral, encoding="jpeg")
    predictor = _predictor(["follow", "furtive"])
    modes = run_model_modes(predictor.modes, ("direct", "follow", "furtive"), behavioral)
    seen: list[float] = []
    values = predict_run(predictor, path, modes, batch=3, progress=seen.append)
    assert values.shape == (7, 20) and seen == pytest.approx([3 / 7, 6 / 7, 1.0])
    with Run(path) as run:
        for t in (0, 3, 6):
            x = torch.empty((1, 12, 94, 168))
            MomentImages(run).write(t, x[0])
            one = predictor(x, torch.tensor([modes[t]]))[0].numpy()
            assert np.allclose(values[t], one, atol=1e-5)


def test_run_scores_equal_evaluates_definition(make_run: Callable[..., Path]) -> None:
    n = 100
    i = np.arange(n)
    behavioral = (i // 4) % 3  # every 30-frame split segment holds all three modes
    path = make_run(n=n, behavioral=behavioral, steer=0.5 + 0.3 * np.sin(i / 9.0))
    config = MomentConfig(segment_frames=30, val_fraction=0.5)
    preds = {}
    for kind in ("multinet", "mtl"):
        p = _predictor(["direct", "follow", "furtive"], kind)
        values = predict_run(p, path, behavioral, batch=100)
        preds[f"{kind}-test"] = RunPrediction.of(values, path, behavioral, config)
    names = ("direct", "follow", "furtive")
    scores = run_scores(preds, {"multinet-test": "multinet", "mtl-test": "mtl"}, names, "val")
    dataset = MomentDataset([path], config, split="val")
    for name, pred in preds.items():
        # the same moments as evaluate's MomentDataset, and the same error of each
        assert pred.moments["val"].tolist() == dataset.frame_index.tolist()
        # the paper's definition written out: the 10th steer (9) and motor (19), squared, averaged
        diff = (pred.values[dataset.frame_index][:, [9, 19]].astype(np.float64)
                - dataset.targets(np.arange(len(dataset)))[:, [9, 19]])
        want = (diff ** 2).mean(axis=1)
        for m, mode in enumerate(names):
            sel = dataset.behavioral == m
            got = scores["models"][name]["losses"][mode]
            assert got["n"] == int(sel.sum()) > 0
            assert got["loss"] == pytest.approx(float(want[sel].mean()), abs=1e-7)
        worst = scores["models"][name]["worst"]
        frames = [w["frame"] for w in worst]
        assert set(frames) <= set(pred.moments["val"].tolist()) and len(frames) <= 10
        assert all(abs(a - b) >= 15 for a in frames for b in frames if a != b)
    mn, mtl = (scores["models"][k]["losses"]["all"]["loss"] for k in ("multinet-test", "mtl-test"))
    assert scores["delta_loss_percent"]["all"] == pytest.approx((mtl - mn) / mn * 100)
    assert scores["disagreement"]["models"] == ["multinet-test", "mtl-test"]
    split = frame_split(n, split_moments(path, config))
    assert {s for s in split} == {"train", "val", None}


def test_no_moments_gives_null_losses_and_a_note(make_run: Callable[..., Path]) -> None:
    path = make_run(n=30, operation=np.ones(30, int))  # the network drove: no moments
    p = _predictor(["direct", "follow", "furtive"])
    values = predict_run(p, path, np.zeros(30, np.int64))
    pred = RunPrediction.of(values, path, np.zeros(30, np.int64), MomentConfig())
    scores = run_scores({"m": pred}, {"m": "multinet"}, ("direct",), "val")
    assert scores["models"]["m"]["losses"]["all"] == {
        "loss": None, "steer": None, "motor": None, "n": 0}
    assert "no val moments" in scores["models"]["m"]["note"] and scores["note"]
    assert scores["delta_loss_percent"] is None and scores["disagreement"] is None


def test_moment_config_comes_from_the_checkpoint() -> None:
    meta = {"train_config": {"moments": {"stride": 3, "val_fraction": 0.2}}}
    assert moment_config(meta).stride == 3
    assert moment_config({}) == MomentConfig()
    with pytest.raises(PredictionError, match="train_config.moments"):
        moment_config({"train_config": {"moments": {"stride": 0}}})
    with pytest.raises(PredictionError, match="must be an object"):
        moment_config({"train_config": {"moments": [1]}})
