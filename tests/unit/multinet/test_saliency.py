"""Saliency per mode (gradient x input) on real networks and a real sample run's moment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import Predictor, list_models, load_predictor
from multinet.moment_images import MomentImages
from multinet.moments import INPUT_SHAPE
from multinet.nets import NetConfig, build_net
from multinet.runs import Run
from multinet.saliency import IMAGES, SaliencyError, heat_uint8, moment_saliency

SAMPLE = Path(__file__).resolve().parents[3] / "sample_data"
MODES = ["direct", "follow", "furtive"]
RIGHT = [IMAGES.index("right t-1"), IMAGES.index("right t")]
LEFT = [IMAGES.index("left t-1"), IMAGES.index("left t")]


@pytest.fixture(scope="module")
def moment() -> torch.Tensor:
    """A real moment: frame 200 of the first sample run, as the network reads it."""
    x = torch.empty(INPUT_SHAPE)
    with Run(SAMPLE / "runs" / "sim-01-direct-day-expert.h5") as run:
        MomentImages(run).write(200, x)
    return x


def left_only(kind: str = "multinet") -> Predictor:
    """A network that reads only the left camera: conv1's weights on the right images' channels
    (3-5: right t-1, 9-11: right t; `multinet.moments.INPUT_SHAPE`) are zero."""
    torch.manual_seed(0)
    nets = {}
    for m in range(len(MODES) if kind == "mtl" else 1):
        net = build_net(NetConfig(kind=kind))
        with torch.no_grad():
            net.conv1.conv.weight[:, 3:6] = 0
            net.conv1.conv.weight[:, 9:12] = 0
        nets[m] = net
    return Predictor("left-only", kind, nets, MODES)


@pytest.mark.parametrize("kind", ["multinet", "mtl", "branched"])
def test_an_image_the_network_does_not_read_has_zero_saliency(moment, kind) -> None:
    s = moment_saliency(left_only(kind), moment)
    assert s.maps.shape == (3, 2, 4, 94, 168)
    assert np.all(s.maps[:, :, RIGHT] == 0)  # exactly zero, not small
    assert np.all(s.maps[:, :, LEFT].reshape(3, 2, -1).max(axis=2) > 0)  # the left ones matter
    assert np.all(s.shares()[:, :, RIGHT] == 0)
    np.testing.assert_allclose(s.shares().sum(axis=2), 1.0, rtol=1e-6)
    heat, scale = heat_uint8(s.maps[0, 0])
    assert scale > 0 and heat[RIGHT].max() == 0 and heat[LEFT].max() == 255


def test_per_mode_maps_differ_for_the_sample_multinet(moment) -> None:
    info = {i.name: i for i in list_models(SAMPLE / "models")}["multinet-sample"]
    predictor = load_predictor(info)
    s = moment_saliency(predictor, moment)
    assert s.modes == tuple(MODES)
    for a in range(3):
        for b in range(a + 1, 3):
            for o in range(2):
                diff = np.abs(s.maps[a, o] - s.maps[b, o]).max()
                assert diff > 1e-3 * s.maps[a, o].max(), (MODES[a], MODES[b], o)
    # the maps explain the outputs the prediction path gives for the same moment and mode
    got = predictor(moment[None].expand(3, -1, -1, -1), torch.arange(3))  # (3, 20)
    np.testing.assert_allclose(s.values, got[:, [9, 19]].numpy(), atol=1e-5)


def test_one_mode_and_its_errors(moment) -> None:
    s = moment_saliency(left_only(), moment, modes=[2])
    assert s.modes == ("furtive",) and s.maps.shape == (1, 2, 4, 94, 168)
    full = moment_saliency(left_only(), moment)
    np.testing.assert_allclose(s.maps[0], full.maps[2], rtol=1e-4, atol=1e-9)
    with pytest.raises(SaliencyError, match="indices in 0..2"):
        moment_saliency(left_only(), moment, modes=[3])
    with pytest.raises(SaliencyError, match="images are"):
        moment_saliency(left_only(), moment[:6])
    partial = left_only("mtl")
    del partial.nets[1]
    assert moment_saliency(partial, moment).modes == ("direct", "furtive")
    with pytest.raises(SaliencyError, match="no network for mode"):
        moment_saliency(partial, moment, modes=[1])


def test_heat_of_an_all_zero_map_is_zero() -> None:
    heat, scale = heat_uint8(np.zeros((4, 94, 168), np.float32))
    assert scale == 0.0 and heat.dtype == np.uint8 and heat.max() == 0
