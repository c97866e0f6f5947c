"""Exported drivers: ONNX and TorchScript files match PyTorch on real moments, carry metadata,
and run without multinet (the car-side example)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import list_models, load_predictor, save_checkpoint
from multinet.export_model import (
    TOLERANCE,
    ExportError,
    export_model,
    load_runner,
    model_for_checkpoint,
    read_export_metadata,
    real_moments,
)
from multinet.nets import NetConfig, build_net

MODES = ["direct", "follow", "furtive"]
REPO = Path(__file__).resolve().parents[3]


def _net(kind: str, seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    net = build_net(NetConfig(kind=kind))
    with torch.no_grad():  # trained-looking BatchNorm statistics, so they must be exported too
        for m in net.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 2.0)
    return net.eval()


def _save(folder: Path, kind: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if kind != "mtl":
        path = folder / f"{kind}.safetensors"
        save_checkpoint(path, _net(kind, 1), {"kind": kind, "modes": MODES, "epoch": 2})
        return path
    for i, mode in enumerate(MODES):
        save_checkpoint(folder / f"mtl-{mode}.safetensors", _net("mtl", 10 + i),
                        {"kind": "mtl", "modes": MODES, "group": "mtl", "mode": mode, "epoch": 2})
    return folder / "mtl-follow.safetensors"


@pytest.fixture
def runs(make_run: Callable[..., Path], tmp_path: Path) -> list[Path]:
    """Two real runs whose frames carry all three modes."""
    b = np.repeat([0, 1, 2], 14)
    return [make_run(n=42, name=f"r{i}.h5", folder=tmp_path, behavioral=np.roll(b, 5 * i),
                     encoding="jpeg") for i in range(2)]


@pytest.mark.parametrize("kind", ["multinet", "mtl", "branched"])
def test_torchscript_matches_pytorch_on_real_moments(tmp_path: Path, runs: list[Path],
                                                     kind: str) -> None:
    info = model_for_checkpoint(_save(tmp_path / "models", kind))
    assert info.kind == kind
    out = tmp_path / f"{kind}.pt"
    report = export_model(info, out, "torchscript", runs=runs, moments=6, repeats=5)
    assert out.is_file() and report.ok and report.parity_max_abs <= TOLERANCE
    assert report.parity_source.startswith("real moments") and report.parity_moments == 6
    assert report.latency_ms > 0 and report.pytorch_latency_ms > 0
    # every mode, and a batch with mixed modes, against the package's own predictor
    images, modes = real_moments(info, runs, 9)
    assert set(modes.tolist()) == {0, 1, 2}
    ours = load_runner(out, "torchscript")(images.numpy(), modes.numpy())  # (9, 20)
    ref = load_predictor(info)(images, modes).numpy()
    assert np.abs(ours - ref).max() <= TOLERANCE
    meta = read_export_metadata(out)
    assert (meta["modes"], meta["kind"], meta["export_format"]) == (MODES, kind, "torchscript")


@pytest.mark.parametrize("kind", ["multinet", "mtl"])
def test_onnx_matches_pytorch_on_real_moments(tmp_path: Path, runs: list[Path], kind: str) -> None:
    pytest.importorskip("onnxruntime", reason="the 'export' extra is not installed")
    pytest.importorskip("onnx", reason="the 'export' extra is not installed")
    info = model_for_checkpoint(_save(tmp_path / "models", kind))
    out = tmp_path / f"{kind}.onnx"
    report = export_model(info, out, "onnx", runs=runs, moments=6, repeats=5)
    assert report.ok and report.parity_max_abs <= TOLERANCE
    images, modes = real_moments(info, runs, 6)
    ours = load_runner(out, "onnx")(images.numpy(), modes.numpy())
    assert np.abs(ours - load_predictor(info)(images, modes).numpy()).max() <= TOLERANCE
    assert read_export_metadata(out)["modes"] == MODES


def test_parity_failure_leaves_no_file(tmp_path: Path, runs: list[Path]) -> None:
    info = list_models(_save(tmp_path / "models", "multinet").parent)[0]
    out = tmp_path / "m.pt"
    with pytest.raises(ExportError, match="differs from PyTorch"):
        export_model(info, out, "torchscript", runs=runs, moments=4, repeats=3, tolerance=-1.0)
    assert not out.exists() and not list(tmp_path.glob(".m.pt*"))


def test_incomplete_mtl_group_is_refused(tmp_path: Path) -> None:
    path = _save(tmp_path / "models", "mtl")
    (tmp_path / "models" / "mtl-furtive.safetensors").unlink()
    with pytest.raises(ExportError, match="furtive"):
        export_model(model_for_checkpoint(path), tmp_path / "x.pt", "torchscript", repeats=3)


def test_car_loop_example_runs_without_multinet(tmp_path: Path, runs: list[Path]) -> None:
    """examples/car_loop.py drives from a run's frames with torch.jit only (multinet blocked)."""
    info = model_for_checkpoint(_save(tmp_path / "models", "multinet"))
    out = tmp_path / "driver.pt"
    export_model(info, out, "torchscript", runs=runs, moments=4, repeats=3)
    argv = [str(out), "--frames-from", str(runs[0]), "--mode", "follow", "--steps", "5"]
    example = str(REPO / "examples" / "car_loop.py")
    code = (f"import sys; sys.modules['multinet'] = None; sys.argv[1:] = {argv!r}; "
            f"import runpy; runpy.run_path({example!r}, run_name='__main__')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("step")]
    assert len(lines) == 5 and "steer" in lines[0] and "motor" in lines[0]
