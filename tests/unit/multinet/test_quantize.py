"""The int8 driver: calibrated on the sample runs, gated against fp32 on their validation split."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import list_models, load_predictor
from multinet.export_model import driving_graph
from multinet.predict import moment_config
from multinet.quantize import (
    GateTolerance,
    OnnxPredictor,
    PixelInput,
    balanced_moments,
    calibrate_and_quantize,
    gate,
)
from viewer.workspace import sample_data_dir

pytest.importorskip("onnxruntime")

SAMPLE = sample_data_dir()
RUNS = sorted((SAMPLE / "runs").glob("*.h5"))


def _multinet():
    return next(i for i in list_models(SAMPLE / "models") if i.kind == "multinet")


@pytest.fixture(scope="module")
def int8_model() -> tuple:
    if not RUNS:
        pytest.skip("no sample runs")
    info = _multinet()
    config = moment_config(info.meta)
    fp32, int8, n = calibrate_and_quantize(info, RUNS, config)
    return info, config, fp32, int8, n


def test_balanced_moments_share_the_modes_equally_and_give_a_small_mode_all_it_has() -> None:
    own = np.array([0] * 100 + [1] * 5 + [2] * 100 + [-1] * 50)
    chosen = balanced_moments(own, 60, 3)
    counts = np.bincount(own[chosen], minlength=3)
    assert counts.tolist() == [27, 5, 28]  # mode 1 has 5; the rest split what it lacks
    assert len(set(chosen.tolist())) == len(chosen)  # no moment twice
    assert (own[chosen] >= 0).all()  # never a mode the model lacks


def test_pixel_input_is_the_same_function() -> None:
    info = _multinet()
    graph = driving_graph(info)
    pixels = PixelInput(driving_graph(info)).eval()
    x = torch.rand((3, 12, 94, 168)) - 0.5
    m = torch.tensor([0, 1, 2])
    with torch.no_grad():
        assert torch.allclose(graph(x, m), pixels(x, m), atol=1e-5)


@pytest.mark.slow
def test_the_sample_multinet_passes_the_int8_gate(int8_model: tuple) -> None:
    info, config, _, int8, n = int8_model
    result = gate(load_predictor(info), OnnxPredictor(int8, info.modes), info, RUNS, config,
                  calibration_moments=n)
    assert result.passed, result.reason
    assert n == 256 and result.moments >= 256
    assert result.within_share >= 0.99 and result.max_abs < 0.02
    for mode in (*info.modes, "all"):
        assert result.losses[mode]["rel"] <= 0.02, (mode, result.losses[mode])
    assert "int8 predicts as fp32 does" in result.reason


@pytest.mark.slow
def test_a_tolerance_the_model_cannot_meet_fails_the_gate_with_its_reason(int8_model: tuple
                                                                          ) -> None:
    info, config, _, int8, _ = int8_model
    strict = GateTolerance(loss_rel=0.0, max_abs=0.0, share=1.0)
    result = gate(load_predictor(info), OnnxPredictor(int8, info.modes), info, RUNS, config,
                  strict, n=64)
    assert not result.passed
    assert result.reason.startswith("int8 is off, fp32 predicts:")
    assert "moved by more than 0" in result.reason and result.max_abs > 0


@pytest.mark.slow
def test_the_fp32_onnx_file_is_the_pytorch_model(int8_model: tuple) -> None:
    info, _, fp32, _, _ = int8_model
    x = torch.rand((4, 12, 94, 168)) - 0.5
    m = torch.tensor([0, 1, 2, 0])
    ours = OnnxPredictor(fp32, info.modes)(x, m)
    assert torch.allclose(ours, load_predictor(info)(x, m), atol=1e-4)


def test_an_onnx_predictor_refuses_a_mode_outside_the_model(tmp_path: Path) -> None:
    info = _multinet()
    from multinet.export_model import export_metadata, to_onnx_bytes

    runner = OnnxPredictor(to_onnx_bytes(driving_graph(info), export_metadata(info, "onnx")),
                           info.modes)
    with pytest.raises(ValueError, match="mode index outside 0..2"):
        runner(torch.zeros((1, 12, 94, 168)), torch.tensor([3]))


def test_a_gate_tolerance_out_of_range_names_the_field() -> None:
    with pytest.raises(ValueError, match="share"):
        GateTolerance(share=0)
    with pytest.raises(ValueError, match="max_abs"):
        GateTolerance(max_abs=-1)
