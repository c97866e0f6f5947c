"""A trained model as one file a car can run without this package: ONNX or TorchScript.

The exported graph is the whole driver, whatever the kind: MultiNet, the branched net, or an
MTL group (all its per-mode networks in one graph; each row takes its mode's output).

    inputs   images   (B, 12, 94, 168) float32 in [-0.5, 0.5]: x / 255 - 0.5 of the four frames
                      [L(t-1), R(t-1), L(t), R(t)], RGB each, channels first
             mode     (B,) int64: the behavioral mode's index in the file's `modes` list
    output   controls (B, 20) float32: 10 steer then 10 motor values, 33 ms apart; a car
                      actuates controls[:, 9] (steer) and controls[:, 19] (motor)

The batch axis is dynamic; a car runs B = 1. The mode is an index, not the one-hot 3x13x26
tensor the network sees, so the car need not know that layout: the graph builds it.
Metadata (JSON: name, kind, modes, inputs, outputs, frame rate) is in the ONNX file's
`metadata_props["multinet"]` and in the TorchScript archive's extra file `multinet.json`.

`export_model` also checks the file: it loads it with its own runtime (onnxruntime or
torch.jit), runs it on real data moments beside PyTorch, and times both at batch 1.
"""

from __future__ import annotations

import io
import json
import statistics
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch
from torch import nn

from multinet.checkpoints import ModelInfo, Predictor, load_checkpoint, load_predictor, write_atomic
from multinet.moments import INPUT_SHAPE, MODE_SHAPE, MomentConfig, MomentDataset
from multinet.predict import ModeMap

ExportFormat = Literal["onnx", "torchscript"]
FORMATS: tuple[str, ...] = get_args(ExportFormat)
FORMAT = "multinet-view exported driver v1"
META_KEY = "multinet"  # ONNX metadata_props key
EXTRA_FILE = "multinet.json"  # TorchScript extra file
OPSET = 17  # onnxruntime >= 1.14 runs it; nothing here needs a newer operator
TOLERANCE = 1e-4  # max abs difference to PyTorch that the parity check accepts
INPUT_NAMES = ("images", "mode")
OUTPUT_NAME = "controls"


class ExportError(ValueError):
    """A model that cannot be exported as asked, or an exported file that fails its check."""


class DrivingGraph(nn.Module):
    """What an exported file computes: (images (B, 12, 94, 168), mode (B,) int64) -> (B, 20).

    MultiNet and branched hold one network; MTL holds one per mode, runs them all (a car's
    batch is 1, and a graph without data-dependent branches exports cleanly) and keeps, for
    each row, the output of its mode's network.
    """

    def __init__(self, nets: Sequence[nn.Module], kind: str, n_modes: int) -> None:
        super().__init__()
        self.nets = nn.ModuleList(nets)
        self.mtl = kind == "mtl"
        self.n_modes = n_modes
        self.register_buffer("mode_ids", torch.arange(n_modes), persistent=False)

    def forward(self, images: torch.Tensor, mode: torch.Tensor) -> torch.Tensor:
        onehot = (mode[:, None] == self.mode_ids[None, :]).to(images.dtype)  # (B, M)
        if not self.mtl:
            planes = onehot[:, :, None, None].expand(-1, -1, *MODE_SHAPE)  # (B, M, 13, 26)
            return self.nets[0](images, planes)  # (B, 20)
        outs = torch.stack([net(images, None) for net in self.nets], dim=1)  # (B, M, 20)
        return (outs * onehot[:, :, None]).sum(1)  # (B, 20): the row's own mode's output


def driving_graph(info: ModelInfo) -> DrivingGraph:
    """Load a listed model's networks (float32, eval) into one DrivingGraph."""
    if info.kind != "mtl":
        return DrivingGraph([load_checkpoint(info.paths[0])[0]], info.kind, len(info.modes)).eval()
    by_mode: dict[str, nn.Module] = {}
    for path in info.paths:
        net, meta = load_checkpoint(path)
        by_mode[str(meta.get("mode"))] = net
    missing = [m for m in info.modes if m not in by_mode]
    if missing:
        raise ExportError(f"MTL model {info.name!r} has no network for mode(s) {missing}; "
                          "train them (an exported driver must answer every mode)")
    return DrivingGraph([by_mode[m] for m in info.modes], "mtl", len(info.modes)).eval()


def model_for_checkpoint(path: Path) -> ModelInfo:
    """The listed model a checkpoint file belongs to (an MTL member gives its whole group)."""
    from multinet.checkpoints import list_models, read_meta

    path = Path(path)
    read_meta(path)  # a clear CheckpointError for a file that is not a checkpoint
    for info in list_models(path.parent):
        if any(p.resolve() == path.resolve() for p in info.paths):
            return info
    raise ExportError(f"{path} is a checkpoint but list_models({path.parent}) does not show it")


def export_metadata(info: ModelInfo, fmt: ExportFormat) -> dict:
    """What the file says about itself: enough for a car loop to feed it and read it."""
    return {
        "format": FORMAT, "export_format": fmt, "name": info.name, "kind": info.kind,
        "modes": list(info.modes), "epoch": info.meta.get("epoch"),
        "checkpoints": [p.name for p in info.paths], "frame_rate": 30.0,
        "inputs": {
            "images": {"shape": ["B", *INPUT_SHAPE], "dtype": "float32",
                       "meaning": "x/255-0.5 of [L(t-1), R(t-1), L(t), R(t)] RGB, channels first"},
            "mode": {"shape": ["B"], "dtype": "int64", "meaning": "index into modes"},
        },
        "outputs": {OUTPUT_NAME: {"shape": ["B", 20], "dtype": "float32",
                                  "meaning": "10 steer then 10 motor in [0, 1]; actuate 9, 19"}},
        "torch": torch.__version__,
    }


def _example_inputs(batch: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    images = torch.rand((batch, *INPUT_SHAPE), generator=g) - 0.5  # (B, 12, 94, 168)
    return images, torch.arange(batch, dtype=torch.int64) % 2  # (B,)


def to_onnx_bytes(graph: DrivingGraph, meta: dict, opset: int = OPSET) -> bytes:
    """The graph as ONNX bytes (the TorchScript-based exporter: no onnxscript needed)."""
    try:
        import onnx
    except ImportError:
        raise ExportError("ONNX export needs the onnx package: pip install "
                          "'multinet-view[export]'") from None
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation and tracer notes
        torch.onnx.export(
            graph, _example_inputs(), buf, dynamo=False, opset_version=opset,
            input_names=list(INPUT_NAMES), output_names=[OUTPUT_NAME],
            dynamic_axes={"images": {0: "batch"}, "mode": {0: "batch"},
                          OUTPUT_NAME: {0: "batch"}})
    model = onnx.load_from_string(buf.getvalue())
    entry = model.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(meta)
    model.producer_name = "multinet-view"
    onnx.checker.check_model(model)
    return model.SerializeToString()


def to_torchscript_bytes(graph: DrivingGraph, meta: dict) -> bytes:
    """The graph traced to TorchScript (no data-dependent branches, so a trace is the whole
    graph), frozen. The trace's own re-run check is off: the parity check does that job."""
    buf = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit is deprecated in favour of torch.export
        traced = torch.jit.freeze(torch.jit.trace(graph, _example_inputs(), check_trace=False))
        torch.jit.save(traced, buf, _extra_files={EXTRA_FILE: json.dumps(meta)})
    return buf.getvalue()


Runner = Callable[[np.ndarray, np.ndarray], np.ndarray]


def onnx_session(model: bytes | Path, threads: int | None = None) -> Any:
    """An onnxruntime CPU session of an ONNX file or its bytes (fp32 or int8)."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise ExportError("running an ONNX file needs onnxruntime: pip install "
                          "'multinet-view[export]'") from None
    options = ort.SessionOptions()
    if threads:
        options.intra_op_num_threads = threads
    source = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(source, options, providers=["CPUExecutionProvider"])


def load_runner(path: Path, fmt: ExportFormat, threads: int | None = None) -> Runner:
    """The exported file, loaded by its own runtime: (images, mode) numpy -> (B, 20) numpy."""
    if fmt == "onnx":
        session = onnx_session(path, threads)
        return lambda images, mode: session.run(None, {"images": images, "mode": mode})[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        module = torch.jit.load(str(path), map_location="cpu")

    def run(images: np.ndarray, mode: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return module(torch.from_numpy(images), torch.from_numpy(mode)).numpy()

    return run


def read_export_metadata(path: Path) -> dict:
    """The JSON metadata an exported file carries (ONNX or TorchScript, told by its content)."""
    path = Path(path)
    data = path.read_bytes()
    if data[:2] == b"PK":  # a TorchScript archive is a zip file
        extra = {EXTRA_FILE: ""}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        return json.loads(extra[EXTRA_FILE])
    import onnx

    model = onnx.load_from_string(data)
    props = {p.key: p.value for p in model.metadata_props}
    if META_KEY not in props:
        raise ExportError(f"{path} has no multinet metadata; was it exported by multinet-view?")
    return json.loads(props[META_KEY])


def real_moments(info: ModelInfo, runs: Sequence[Path],
                 n: int = 32) -> tuple[torch.Tensor, torch.Tensor]:
    """n moments spread evenly over runs, of modes the model knows.

    Returns images (n, 12, 94, 168) and mode indices (n,) in the model's own mode order.
    """
    dataset = MomentDataset(list(runs), MomentConfig(operation_modes=("expert", "autonomous",
                                                                      "correctional")))
    mode_map = ModeMap(info.modes, info.name)
    usable = np.flatnonzero(mode_map.known(dataset.behavioral))
    if usable.size == 0:
        raise ExportError(f"the runs hold no moments of the model's modes {info.modes}")
    chosen = usable[np.linspace(0, usable.size - 1, min(n, usable.size)).round().astype(int)]
    batch = dataset.batch(chosen)
    return batch["images"], mode_map(batch["mode_index"])


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    for _ in range(max(3, repeats // 10)):  # warm-up: allocations, kernel choice
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


@dataclass
class ExportReport:
    """What an export wrote and how the file compares with PyTorch."""

    path: str
    format: str
    name: str
    kind: str
    modes: list[str]
    bytes: int
    parity_max_abs: float
    parity_moments: int
    parity_source: str  # "real moments from N runs" or "random inputs"
    tolerance: float
    latency_ms: float  # the exported file, batch 1, median
    pytorch_latency_ms: float  # Predictor (eager PyTorch), batch 1, median, same process
    threads: int

    @property
    def ok(self) -> bool:
        return self.parity_max_abs <= self.tolerance

    def to_dict(self) -> dict:
        return {**asdict(self), "ok": self.ok}


def check_parity(runner: Runner, predictor: Predictor, images: torch.Tensor,
                 modes: torch.Tensor) -> float:
    """Max abs difference of runner's and PyTorch's outputs, row by row at batch 1 (as a car)."""
    worst = 0.0
    for i in range(images.shape[0]):
        x, m = images[i : i + 1], modes[i : i + 1]  # (1, 12, 94, 168), (1,)
        ours = runner(x.numpy(), m.numpy())  # (1, 20)
        ref = predictor(x, m).numpy()  # (1, 20)
        worst = max(worst, float(np.abs(ours - ref).max()))
    return worst


def export_model(info: ModelInfo, out: Path, fmt: ExportFormat, *,
                 runs: Sequence[Path] = (), moments: int = 32, repeats: int = 100,
                 tolerance: float = TOLERANCE) -> ExportReport:
    """Write `info` as an ONNX or TorchScript file at `out` (atomically), then check it.

    The parity check runs the file beside the PyTorch Predictor on `moments` real moments of
    `runs` (random inputs when no runs are given) and raises ExportError, leaving no file,
    when the two differ by more than `tolerance`. Latency is the median of `repeats` batch-1
    calls of each, measured in this process one after the other.
    """
    if fmt not in FORMATS:
        raise ExportError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    out = Path(out)
    graph = driving_graph(info)
    meta = export_metadata(info, fmt)
    data = to_onnx_bytes(graph, meta) if fmt == "onnx" else to_torchscript_bytes(graph, meta)
    tmp = out.with_name(f".{out.name}.check")
    write_atomic(tmp, data)
    try:
        runner = load_runner(tmp, fmt)
        predictor = load_predictor(info)
        if runs:
            images, modes = real_moments(info, runs, moments)
            source = f"real moments from {len(runs)} run(s)"
        else:
            images, modes = _example_inputs(moments)
            modes = modes % len(info.modes)
            source = "random inputs"
        worst = check_parity(runner, predictor, images, modes)
        if not worst <= tolerance:
            raise ExportError(f"the {fmt} file differs from PyTorch by {worst:.3g} (> "
                              f"{tolerance:g}) on {source}; nothing was written to {out}")
        x, m = images[:1], modes[:1]
        xn, mn = x.numpy(), m.numpy()
        exported_ms = _median_ms(lambda: runner(xn, mn), repeats)
        pytorch_ms = _median_ms(lambda: predictor(x, m), repeats)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return ExportReport(
        path=str(out), format=fmt, name=info.name, kind=info.kind, modes=list(info.modes),
        bytes=len(data), parity_max_abs=worst, parity_moments=int(images.shape[0]),
        parity_source=source, tolerance=tolerance, latency_ms=exported_ms,
        pytorch_latency_ms=pytorch_ms, threads=torch.get_num_threads())


__all__ = [
    "FORMATS",
    "TOLERANCE",
    "DrivingGraph",
    "ExportError",
    "ExportFormat",
    "ExportReport",
    "check_parity",
    "driving_graph",
    "export_metadata",
    "export_model",
    "load_runner",
    "model_for_checkpoint",
    "onnx_session",
    "read_export_metadata",
    "real_moments",
]
