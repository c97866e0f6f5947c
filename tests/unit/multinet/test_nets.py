"""Z2Color in its three kinds: shapes, parameter counts, and who listens to the mode."""

from __future__ import annotations

import pytest
import torch

from multinet.nets import (
    NetConfig,
    build_net,
    count_parameters,
    feature_shapes,
    mode_index,
    mode_tensor,
    parameter_counts,
    prepare_for_inference,
)

# Hand count for the paper's Z2Color (weights + biases + BatchNorm affine), 3 modes:
CONV1 = 12 * 96 * 11 * 11 + 96 + 2 * 96
HEAD = 2560 * 512 + 512 + 2 * 512 + 512 * 20 + 20
CONV2_MTL = 96 * 256 * 3 * 3 + 256 + 2 * 256
CONV2_MULTINET = (96 + 3) * 256 * 3 * 3 + 256 + 2 * 256


def _inputs(b: int = 4, n_modes: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    images = torch.rand(b, 12, 94, 168, generator=g) - 0.5
    return images, mode_tensor(torch.arange(b) % n_modes, n_modes)


@pytest.mark.parametrize("kind", ["multinet", "mtl", "branched"])
def test_output_shape(kind: str) -> None:
    net = build_net(NetConfig(kind=kind)).eval()
    images, modes = _inputs()
    assert net(images, modes).shape == (4, 20)


def test_feature_shapes_match_the_paper() -> None:
    assert feature_shapes(NetConfig()) == ((13, 26), 256 * 2 * 5)


def test_parameter_counts_by_hand() -> None:
    counts = parameter_counts()
    assert counts["multinet"] == CONV1 + CONV2_MULTINET + HEAD == 1_691_060
    assert counts["mtl_one"] == CONV1 + CONV2_MTL + HEAD
    assert counts["mtl_all"] == 3 * counts["mtl_one"]
    assert counts["branched"] == CONV1 + CONV2_MTL + 3 * HEAD
    # MultiNet costs about a third of the three MTL networks together
    assert counts["multinet"] / counts["mtl_all"] == pytest.approx(0.335, abs=0.001)


def test_number_of_modes_is_configurable() -> None:
    names = ("direct", "follow", "furtive", "race", "play")
    net = build_net(NetConfig(kind="multinet", mode_names=names)).eval()
    images, modes = _inputs(5, 5)
    assert net(images, modes).shape == (5, 20)
    assert net.conv2.conv.in_channels == 96 + 5


def test_mode_changes_multinet_and_not_mtl() -> None:
    images, _ = _inputs(2)
    as_direct = mode_tensor(torch.tensor([0, 0]), 3)
    as_furtive = mode_tensor(torch.tensor([2, 2]), 3)
    for kind, changes in [("multinet", True), ("branched", True), ("mtl", False)]:
        torch.manual_seed(1)
        net = build_net(NetConfig(kind=kind)).eval()
        with torch.no_grad():
            a, b = net(images, as_direct), net(images, as_furtive)
        assert (not torch.allclose(a, b)) is changes, kind


def test_mode_is_concatenated_after_the_image_features() -> None:
    """Concat order: 96 image channels first, then the mode channels (documented in nets.py)."""
    torch.manual_seed(0)
    net = build_net(NetConfig(kind="multinet")).eval()
    with torch.no_grad():
        net.conv2.conv.weight[:, 96:] = 0  # silence the mode channels only
    images, modes = _inputs(2)
    with torch.no_grad():
        assert torch.allclose(net(images, modes), net(images, torch.zeros_like(modes)))


def test_multinet_without_mode_is_a_clear_error() -> None:
    net = build_net(NetConfig(kind="multinet"))
    with pytest.raises(ValueError, match="behavioral mode"):
        net(torch.zeros(1, 12, 94, 168))


def test_bad_config_names_the_value() -> None:
    with pytest.raises(ValueError, match="'lstm'"):
        NetConfig(kind="lstm")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="empty"):
        NetConfig(mode_names=())


def test_config_round_trip() -> None:
    c = NetConfig(kind="branched", mode_names=("a", "b"))
    assert NetConfig.from_dict(c.to_dict()) == c


def test_mode_tensor_round_trip() -> None:
    index = torch.tensor([2, 0, 1])
    t = mode_tensor(index, 3)
    assert t.shape == (3, 3, 13, 26)
    assert t[0, 2].eq(1).all() and t[0, :2].eq(0).all()
    assert torch.equal(mode_index(t), index)


def test_inference_path_matches_training_path() -> None:
    """channels_last + inference_mode gives the same numbers as the plain eager net."""
    torch.manual_seed(0)
    net = build_net(NetConfig()).eval()
    images, modes = _inputs()
    with torch.no_grad():
        expected = net(images, modes)
    fast = prepare_for_inference(net)
    with torch.inference_mode():
        got = fast(images.contiguous(memory_format=torch.channels_last), modes)
    assert torch.allclose(got, expected, atol=1e-5)
    assert count_parameters(fast) == parameter_counts()["multinet"]
