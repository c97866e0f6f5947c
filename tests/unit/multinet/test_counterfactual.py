"""Counterfactual modes and mode sensitivity (multinet/counterfactual.py) on real networks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import Predictor, list_models, load_predictor
from multinet.counterfactual import (
    NO_DIFFERENCE_M,
    mode_pairs,
    mode_paths,
    predict_modes,
    predict_run_modes,
    run_sensitivity,
    sensitivity,
    summary,
)
from multinet.moment_images import MomentImages
from multinet.moments import INPUT_SHAPE
from multinet.nets import NetConfig, build_net
from multinet.predict import predict_run
from multinet.runs import Run
from multinet.trajectory import run_geometry
from tests.mode_blind import MODES, mode_blind_net

SAMPLE = Path(__file__).resolve().parents[3] / "sample_data"


def _images(run_path: Path, frames: list[int]) -> torch.Tensor:
    x = torch.empty((len(frames), *INPUT_SHAPE))
    with Run(run_path) as run:
        images = MomentImages(run)
        for j, t in enumerate(frames):
            images.write(t, x[j])
    return x


def test_mode_blind_multinet_has_zero_sensitivity_everywhere(make_run) -> None:
    path = make_run(n=24, behavioral=np.repeat([0, 1, 2], 8))
    predictor = Predictor("blind", "multinet", {0: mode_blind_net()}, MODES)
    values = predict_run_modes(predictor, path, 24, 3, batch=10)  # (24, 3, 20)
    assert values.shape == (24, 3, 20)
    assert np.array_equal(values[:, 0], values[:, 1]) and np.array_equal(values[:, 0], values[:, 2])
    with Run(path) as run:
        sens = run_sensitivity(values, MODES, run_geometry(run, 1))
    assert sens.pair_m.shape == (24, 3)
    assert np.all(sens.max_m == 0.0)
    s = summary(sens)
    assert s["ignores_mode"] is True
    assert s["changes_nothing"] == 1.0
    assert s["moments"] == 23  # frame 0 has no real t-1
    assert all(v == 0.0 for v in s["median_m"].values())


def test_whole_run_under_each_mode_is_predict_run_with_that_mode(make_run) -> None:
    """The batched counterfactual run is the one prediction path with every frame in mode m."""
    path = make_run(n=14)
    torch.manual_seed(3)
    predictor = Predictor("mn", "multinet", {0: build_net(NetConfig())}, MODES)
    values = predict_run_modes(predictor, path, 14, 3, batch=5)
    for m in range(3):
        plain = predict_run(predictor, path, np.full(14, m), batch=5)
        np.testing.assert_allclose(values[:, m], plain, atol=1e-6)
    assert np.abs(values[:, 0] - values[:, 2]).max() > 0  # the one-hot does reach the net


def test_progress_reaches_one(make_run) -> None:
    path = make_run(n=12)
    seen: list[float] = []
    predictor = Predictor("blind", "multinet", {0: mode_blind_net()}, MODES)
    predict_run_modes(predictor, path, 12, 3, batch=5, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) == 3


def test_shipped_multinet_listens_to_the_mode() -> None:
    info = {m.name: m for m in list_models(SAMPLE / "models")}["multinet-sample"]
    predictor = load_predictor(info)
    run_path = SAMPLE / "runs" / "sim-01-direct-day-expert.h5"
    x = _images(run_path, [100, 400, 700])
    values = predict_modes(predictor, x, len(info.modes))  # (3, 3, 20)
    for m in range(3):  # each mode's row is the Predictor's own answer in that mode
        np.testing.assert_allclose(values[:, m], predictor(x, torch.full((3,), m)).numpy(),
                                   atol=1e-6)
    with Run(run_path) as run:
        sens = run_sensitivity(values, info.modes, run_geometry(run, 1))
    assert np.all(sens.max_m > 0)
    assert np.all(sens.pair_m > 0)


def test_mtl_runs_each_modes_own_network() -> None:
    torch.manual_seed(1)
    nets = {m: build_net(NetConfig(kind="mtl")).eval() for m in range(3)}
    predictor = Predictor("mtl", "mtl", nets, MODES)
    x = torch.rand((2, *INPUT_SHAPE))
    values = predict_modes(predictor, x, 3)
    with torch.inference_mode():
        for m, net in nets.items():
            np.testing.assert_allclose(values[:, m], net(x).numpy(), atol=1e-5)
    geometry = run_geometry(_RunStub(), 1)
    assert np.all(sensitivity(mode_paths(values, geometry), MODES).max_m > 0)


class _RunStub:
    """Only the attributes run_geometry reads (a run's default car and camera)."""

    attrs: dict = {}
    width, height, frame_rate, path = 168, 94, 30.0, Path("stub.h5")


def test_distances_are_metres_at_the_tenth_step() -> None:
    paths = np.zeros((2, 3, 11, 2))
    paths[0, 1, 10] = (3.0, 4.0)  # follow ends 5 m from direct and furtive
    paths[1, 2, 10] = (0.0, 0.01)  # 1 cm apart: changes nothing
    paths[1, 2, 5] = (9.0, 9.0)  # an earlier step does not count
    sens = sensitivity(paths, MODES)
    assert sens.pairs == (("direct", "follow"), ("direct", "furtive"), ("follow", "furtive"))
    np.testing.assert_allclose(sens.pair_m[0], [5.0, 0.0, 5.0])
    np.testing.assert_allclose(sens.max_m, [5.0, 0.01])
    assert sens.changes_nothing().tolist() == [False, True]
    s = summary(sens, frames=np.array([0, 1]))
    assert s["changes_nothing"] == 0.5 and s["ignores_mode"] is False
    assert s["changes_nothing_pair"] == {"direct-follow": 0.5, "direct-furtive": 1.0,
                                         "follow-furtive": 0.5}
    assert s["median_m"]["direct-follow"] == pytest.approx(2.5)
    assert s["threshold_m"] == NO_DIFFERENCE_M


def test_one_mode_model_has_no_pairs() -> None:
    sens = sensitivity(np.zeros((4, 1, 11, 2)), ["follow"])
    assert mode_pairs(["follow"]) == [] and sens.pair_m.shape == (4, 0)
    assert np.all(sens.max_m == 0)


def test_model_summary_pools_the_runs_counted_moments() -> None:
    from multinet.counterfactual import CounterfactualError, model_summary

    a = np.zeros((3, 3, 11, 2))
    a[:, 0, 10] = (1.0, 0.0)  # direct ends 1 m from the others at every frame
    b = np.zeros((5, 3, 11, 2))  # a run where the modes agree
    pooled = model_summary([sensitivity(a, MODES), sensitivity(b, MODES)])
    assert pooled["moments"] == 2 + 4  # frame 0 of each run is not counted
    assert pooled["changes_nothing"] == pytest.approx(4 / 6)
    assert pooled["ignores_mode"] is False
    with pytest.raises(CounterfactualError):
        model_summary([])
    with pytest.raises(CounterfactualError):
        model_summary([sensitivity(a, MODES), sensitivity(np.zeros((2, 1, 11, 2)), ["follow"])])
