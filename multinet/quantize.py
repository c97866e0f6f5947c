"""An int8 driver: the ONNX export statically quantized (QDQ, per channel), and its gate.

On a CPU without AVX-512 the fp32 network is bound by sgemm (Z2Color: ~449 MFLOP a moment);
onnxruntime's int8 kernels run its conv1 (~90 % of the FLOPs) faster: 1.6x ONNX fp32 on this
machine. Quantization moves the outputs, so an int8 file is only used where it predicts as the
fp32 model does:

- calibration on real moments of the workspace's own runs (the train split, a few hundred,
  balanced over the model's modes): random inputs moved outputs by up to 0.12;
- the gate, on the validation split, int8 against fp32: each mode's validation loss (the
  paper's, `multinet.predict.ModeLosses`) within `loss_rel` (2 %, relative), and the 10th steer
  and 10th motor within `max_abs` (0.01) on `share` (99 %) of the moments.

`OnnxPredictor` runs an exported file (fp32 or int8) with the `Predictor`'s call signature, so
`multinet.predict.predict_run` takes it as its backend: one prediction path, two engines.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from multinet.checkpoints import ModelInfo, load_predictor, write_atomic
from multinet.export_model import (
    INPUT_NAMES,
    ExportError,
    driving_graph,
    export_metadata,
    onnx_session,
    to_onnx_bytes,
)
from multinet.moments import MomentConfig, MomentDataset
from multinet.predict import MOTOR_10, STEER_10, ModeLosses, ModeMap, Predict, squared_errors
from multinet.safe_open import read_regular

CALIBRATION_MOMENTS = 256  # train-split moments the activation ranges are measured on
GATE_MOMENTS = 512  # validation moments the gate compares, spread evenly (all when fewer)
BATCH = 32  # moments per forward pass while calibrating and gating
MAX_GATE_BYTES = 1 << 20  # a gate result is a few hundred bytes of JSON


class QuantizeError(ExportError):
    """A model that cannot be quantized (no moments of its modes, no onnxruntime)."""


@dataclass(frozen=True)
class GateTolerance:
    """What "predicts as the fp32 model does" means (issue 18's numbers)."""

    loss_rel: float = 0.02  # per-mode validation loss, |int8 - fp32| / fp32
    max_abs: float = 0.01  # 10th steer and 10th motor, |int8 - fp32| ...
    share: float = 0.99  # ... within max_abs on this share of the moments

    def __post_init__(self) -> None:
        for name in ("loss_rel", "max_abs"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < self.share <= 1:
            raise ValueError(f"share must be in (0, 1], got {self.share!r}")


@dataclass
class GateResult:
    """The int8 file against fp32 on the validation split: passed, and why (or why not)."""

    passed: bool
    reason: str
    moments: int  # validation moments compared
    calibration_moments: int
    within_share: float  # share of moments whose 10th steer and motor are within max_abs
    max_abs: float  # worst |int8 - fp32| of the 10th steer or motor
    losses: dict[str, dict[str, float | int | None]] = field(default_factory=dict)
    tolerance: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> GateResult:
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})


# ---- running an exported file -------------------------------------------------------------


class OnnxPredictor:
    """An ONNX driver in onnxruntime with the Predictor's call: (images, modes) -> (B, 20)."""

    def __init__(self, model: bytes | Path, modes: Sequence[str], *, name: str = "the model",
                 threads: int | None = None) -> None:
        self.session = onnx_session(model, threads)
        self.modes, self.name = list(modes), name

    def __call__(self, images: torch.Tensor, modes: torch.Tensor) -> torch.Tensor:
        """images (B, 12, 94, 168) float32, modes (B,) int64 -> (B, 20) float32 on the CPU."""
        modes = torch.as_tensor(modes, dtype=torch.int64).reshape(-1)
        if modes.numel() and (int(modes.min()) < 0 or int(modes.max()) >= len(self.modes)):
            raise ValueError(f"mode index outside 0..{len(self.modes) - 1}: {modes.tolist()}")
        x = np.ascontiguousarray(images.detach().cpu().numpy(), dtype=np.float32)
        feed = dict(zip(INPUT_NAMES, (x, modes.numpy()), strict=True))
        return torch.from_numpy(self.session.run(None, feed)[0])


# ---- moments -----------------------------------------------------------------------------


def _dataset(info: ModelInfo, runs: Sequence[Path], config: MomentConfig,
             split: str) -> tuple[MomentDataset, np.ndarray, ModeMap]:
    dataset = MomentDataset(list(runs), config, split)  # type: ignore[arg-type]
    mode_map = ModeMap(info.modes, info.name)
    own = mode_map(dataset.behavioral)  # (n,) model's index, -1: a mode it lacks
    return dataset, own, mode_map


def balanced_moments(own: np.ndarray, n: int, n_modes: int) -> np.ndarray:
    """Up to n moment indices, as equal a share per mode as the moments allow, each mode's
    spread evenly over its moments (so one stretch of one run does not set every range)."""
    pools = [np.flatnonzero(own == m) for m in range(n_modes)]
    pools = [p for p in pools if p.size]
    chosen: list[np.ndarray] = []
    left, modes_left = n, len(pools)
    for pool in sorted(pools, key=len):  # small modes first; what they lack goes to the rest
        take = min(pool.size, left // max(modes_left, 1))
        chosen.append(pool[np.linspace(0, pool.size - 1, take).round().astype(int)] if take
                      else pool[:0])
        left, modes_left = left - take, modes_left - 1
    return np.sort(np.concatenate(chosen)) if chosen else np.zeros(0, np.int64)


def _batches(dataset: MomentDataset, indices: np.ndarray, mode_map: ModeMap
             ) -> Iterator[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """(images (B, 12, 94, 168), the model's modes (B,), targets (B, 20)) in BATCH moments."""
    for start in range(0, len(indices), BATCH):
        batch = dataset.batch(indices[start : start + BATCH], shared=False)
        yield batch["images"], mode_map(batch["mode_index"]), batch["targets"]


# ---- quantization ------------------------------------------------------------------------


class PixelInput(torch.nn.Module):
    """The driving graph with conv1 reading pixels 0..255 instead of x / 255 - 0.5.

    conv(x / 255 - 0.5, W) + b = conv(x, W / 255) + (b - 0.5 * sum W): the same function, but
    conv1's input, quantized with scale 1 and zero point 0, is then exact (the pixels are
    whole numbers), where the [-0.5, 0.5] grid puts every pixel half a step off. The file's
    inputs stay the driver's (`multinet.export_model`).
    """

    def __init__(self, graph: torch.nn.Module) -> None:
        super().__init__()
        self.graph = graph
        with torch.no_grad():
            for net in graph.nets:
                conv = net.conv1.conv
                conv.bias -= 0.5 * conv.weight.sum((1, 2, 3))
                conv.weight /= 255.0

    def forward(self, images: torch.Tensor, mode: torch.Tensor) -> torch.Tensor:
        return self.graph(images * 255.0 + 127.5, mode)  # (B, 20); pixels (B, 12, 94, 168)


def quantize_onnx(fp32: bytes, calibration: Sequence[tuple[np.ndarray, np.ndarray]]) -> bytes:
    """fp32 ONNX bytes (of a `PixelInput` graph) -> int8 QDQ bytes: per-channel int8 weights,
    uint8 activations whose ranges (MinMax) are measured on `calibration`, a list of
    (images, modes) batches; conv1's pixel input exactly (scale 1, zero point 0).

    Weights use 7 bits (`reduce_range`): on AVX2 without VNNI onnxruntime's u8 x s8 kernel
    adds pairs of products in int16, and 255 x 127 x 2 overflows it. Measured on the sample
    MultiNet: full-range weights moved the 10th steer/motor by up to 0.034 (67 % of moments
    within 0.01), 7-bit weights by 0.005 (100 %). Only conv1 (its conv, pool and BatchNorm,
    ~90 % of the FLOPs) is int8; conv2 and the head stay fp32. Quantizing them too moved the
    trained sample MultiNet of issue 23 (z-scored targets, 60k samples) by up to 0.1 on 3.3 %
    of moments and furtive's loss by 12 %, and the gate refused it; conv1 alone: 100 % within
    0.01. Measured in one process, 64-moment batches on the 2-core machine: ONNX fp32 467,
    this int8 754, PyTorch fp32 335 moments/s.
    """
    try:
        import onnx
        from onnxruntime.quantization import (
            CalibrationDataReader,
            QuantFormat,
            QuantType,
            quantize_static,
        )
        from onnxruntime.quantization.shape_inference import quant_pre_process
    except ImportError:
        raise QuantizeError("int8 quantization needs onnx and onnxruntime: pip install "
                            "'multinet-view[export]'") from None

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.feeds = iter([dict(zip(INPUT_NAMES, b, strict=True)) for b in calibration])

        def get_next(self) -> dict | None:
            return next(self.feeds, None)

    with tempfile.TemporaryDirectory(prefix="multinet-int8-") as tmp:
        src, pre, out = (Path(tmp) / n for n in ("fp32.onnx", "pre.onnx", "int8.onnx"))
        src.write_bytes(fp32)
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        nodes = onnx.load(str(pre)).graph.node
        pixels = {n.input[0] for n in nodes if n.op_type == "Conv" and "conv1" in n.input[1]}
        exact = {"scale": np.array(1.0, np.float32), "zero_point": np.array(0, np.uint8)}
        quantize_static(
            str(pre), str(out), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
            reduce_range=True, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            nodes_to_exclude=[n.name for n in nodes if "conv1" not in n.name],  # see above
            extra_options={"TensorQuantOverrides": {p: [dict(exact)] for p in pixels}})
        return out.read_bytes()


def calibrate_and_quantize(info: ModelInfo, runs: Sequence[Path], config: MomentConfig,
                           n: int = CALIBRATION_MOMENTS) -> tuple[bytes, bytes, int]:
    """The model's fp32 ONNX bytes (pixel input), its int8 bytes calibrated on n
    mode-balanced train-split moments of `runs`, and how many moments calibrated it."""
    dataset, own, mode_map = _dataset(info, runs, config, "train")
    chosen = balanced_moments(own, n, len(info.modes))
    if chosen.size == 0:
        raise QuantizeError(f"no training moments of {info.name}'s modes {info.modes} in "
                            f"{len(runs)} run(s) to calibrate int8 on")
    calibration = [(x.numpy(), m.numpy()) for x, m, _ in _batches(dataset, chosen, mode_map)]
    meta = export_metadata(info, "onnx")
    fp32 = to_onnx_bytes(PixelInput(driving_graph(info)).eval(), {**meta, "int8": True})
    return fp32, quantize_onnx(fp32, calibration), int(chosen.size)


# ---- the gate ------------------------------------------------------------------------------


def gate(fp32: Predict, int8: Predict, info: ModelInfo, runs: Sequence[Path],
         config: MomentConfig, tolerance: GateTolerance = GateTolerance(),  # noqa: B008
         n: int = GATE_MOMENTS, calibration_moments: int = 0) -> GateResult:
    """Compare int8 with fp32 on up to n validation moments of `runs` (see the module doc)."""
    dataset, own, mode_map = _dataset(info, runs, config, "val")
    usable = np.flatnonzero(own >= 0)
    chosen = usable[np.linspace(0, usable.size - 1, min(n, usable.size)).round().astype(int)]
    tol = asdict(tolerance)
    if chosen.size == 0:
        return GateResult(False, "no validation moments of the model's modes to check int8 on",
                          0, calibration_moments, 0.0, float("nan"), {}, tol)
    acc = {"fp32": ModeLosses(tuple(info.modes)), "int8": ModeLosses(tuple(info.modes))}
    diffs = []
    for images, modes, targets in _batches(dataset, chosen, mode_map):
        a, b = fp32(images, modes).numpy(), int8(images, modes).numpy()  # (B, 20) each
        acc["fp32"].add(squared_errors(a, targets), modes.numpy())
        acc["int8"].add(squared_errors(b, targets), modes.numpy())
        diffs.append(np.abs(a - b)[:, [STEER_10, MOTOR_10]].max(axis=1))  # (B,)
    diff = np.concatenate(diffs)
    within = float((diff <= tolerance.max_abs).mean())
    losses, problems = _compare_losses(acc["fp32"].result(), acc["int8"].result(), tolerance)
    if within < tolerance.share:
        problems.append(f"the 10th steer/motor moved by more than {tolerance.max_abs:g} on "
                        f"{1 - within:.1%} of {diff.size} validation moments (at most "
                        f"{1 - tolerance.share:.0%} may; worst {diff.max():.3g})")
    passed = not problems
    reason = ("int8 predicts as fp32 does on the validation split: " if passed else
              "int8 is off, fp32 predicts: ") + (
        "; ".join(problems) if problems else
        f"10th steer/motor within {tolerance.max_abs:g} on {within:.1%} of {diff.size} moments, "
        f"every mode's loss within {tolerance.loss_rel:.0%}")
    return GateResult(passed, reason, int(diff.size), calibration_moments, within,
                      float(diff.max()), losses, tol)


def _compare_losses(fp32: dict, int8: dict, tolerance: GateTolerance
                    ) -> tuple[dict[str, dict], list[str]]:
    """Per mode (and all): both losses and the relative change; a problem per mode off."""
    out, problems = {}, []
    for mode, ref in fp32.items():
        a, b = ref["loss"], int8[mode]["loss"]
        if a is None or b is None:
            out[mode] = {"fp32": a, "int8": b, "rel": None, "n": ref["n"]}
            continue
        rel = abs(b - a) / a if a > 0 else (0.0 if b == a else float("inf"))
        out[mode] = {"fp32": a, "int8": b, "rel": rel, "n": ref["n"]}
        if not rel <= tolerance.loss_rel:
            problems.append(f"{mode}'s validation loss moved by {rel:.1%} ({a:.4g} -> {b:.4g}; "
                            f"at most {tolerance.loss_rel:.0%})")
    return out, problems


# ---- the whole preparation, cached by the caller ------------------------------------------


def prepare_int8(info: ModelInfo, runs: Sequence[Path], config: MomentConfig, out: Path,
                 tolerance: GateTolerance = GateTolerance()) -> GateResult:  # noqa: B008
    """Quantize `info`, gate it, and write the int8 file at `out` (atomic) when it passes.

    The gate's result is returned either way; a failed gate leaves no file.
    """
    fp32_bytes, int8_bytes, n_cal = calibrate_and_quantize(info, runs, config)
    result = gate(load_predictor(info), OnnxPredictor(int8_bytes, info.modes, name=info.name),
                  info, runs, config, tolerance, calibration_moments=n_cal)
    if result.passed:
        write_atomic(Path(out), int8_bytes)
    return result


def export_int8(info: ModelInfo, out: Path, runs: Sequence[Path], *,
                tolerance: GateTolerance = GateTolerance(),  # noqa: B008
                repeats: int = 100) -> dict:
    """`export-model --format onnx --int8`: the int8 driver for a car with an int8 runtime.

    Calibrated and gated as the server's (`prepare_int8`, on the model's own split of `runs`);
    a failed gate raises QuantizeError naming why, and writes nothing. The report holds the
    gate's figures and the batch-1 latency of the int8 file beside eager PyTorch.
    """
    from multinet.export_model import _median_ms

    if not runs:
        raise QuantizeError("int8 needs runs to calibrate on and to check against fp32: "
                            "give --runs, or export from a workspace's models/")
    from multinet.predict import moment_config

    config = moment_config(info.meta)
    out = Path(out)
    result = prepare_int8(info, runs, config, out, tolerance)
    if not result.passed:
        raise QuantizeError(f"{result.reason}; nothing was written to {out}")
    runner, predictor = OnnxPredictor(out, info.modes), load_predictor(info)
    x, m = torch.rand((1, 12, 94, 168)) - 0.5, torch.zeros(1, dtype=torch.int64)
    return {
        "path": str(out), "format": "onnx", "int8": True, "name": info.name,
        "kind": info.kind, "modes": list(info.modes), "bytes": out.stat().st_size,
        "gate": result.to_dict(), "ok": True,
        "latency_ms": _median_ms(lambda: runner(x, m), repeats),
        "pytorch_latency_ms": _median_ms(lambda: predictor(x, m), repeats),
        "threads": torch.get_num_threads(),
    }


def read_gate(path: Path) -> GateResult | None:
    """A gate result written by `write_gate`; None when missing or unreadable (recompute)."""
    try:
        return GateResult.from_dict(json.loads(read_regular(path, MAX_GATE_BYTES, "int8 gate")))
    except (OSError, ValueError, TypeError, KeyError):
        return None


def write_gate(path: Path, result: GateResult) -> None:
    write_atomic(Path(path), json.dumps(result.to_dict(), indent=1).encode())


__all__ = [
    "CALIBRATION_MOMENTS",
    "GATE_MOMENTS",
    "GateResult",
    "GateTolerance",
    "OnnxPredictor",
    "PixelInput",
    "QuantizeError",
    "balanced_moments",
    "calibrate_and_quantize",
    "export_int8",
    "gate",
    "prepare_int8",
    "quantize_onnx",
    "read_gate",
    "write_gate",
]
