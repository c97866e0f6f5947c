"""`multinet-view export-model --format onnx --int8`: a file onnxruntime loads, gated vs fp32."""

from __future__ import annotations

import json

import numpy as np
import pytest

from multinet.export_model import read_export_metadata
from viewer.cli import main
from viewer.workspace import sample_data_dir

ort = pytest.importorskip("onnxruntime")
SAMPLE = sample_data_dir()


@pytest.mark.slow
def test_export_model_int8_writes_a_file_onnxruntime_runs(tmp_path, capsys) -> None:
    if not any((SAMPLE / "runs").glob("*.h5")):
        pytest.skip("no sample runs")
    out = tmp_path / "car.int8.onnx"
    rc = main(["export-model", str(SAMPLE / "models" / "multinet-sample.safetensors"),
               "--int8", "--out", str(out), "--repeats", "5"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "as onnx int8" in printed and "int8 predicts as fp32 does" in printed
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    ops = {n.op_type for n in __import__("onnx").load(str(out)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops  # QDQ: really int8
    x = np.random.default_rng(0).random((2, 12, 94, 168), np.float32) - 0.5
    controls = session.run(None, {"images": x, "mode": np.array([0, 2], np.int64)})[0]
    assert controls.shape == (2, 20) and np.isfinite(controls).all()
    meta = read_export_metadata(out)
    assert meta["int8"] is True and meta["modes"] == ["direct", "follow", "furtive"]
    report = json.loads((tmp_path / "car.int8.onnx.json").read_text())
    assert report["gate"]["passed"] and report["gate"]["within_share"] >= 0.99


def test_int8_is_for_onnx_only(tmp_path, capsys) -> None:
    rc = main(["export-model", str(SAMPLE / "models" / "multinet-sample.safetensors"),
               "--int8", "--format", "torchscript", "--out", str(tmp_path / "x.pt")])
    assert rc == 2
    assert "--int8 is for --format onnx" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()
