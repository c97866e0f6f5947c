"""`multinet-view export-model CKPT --format onnx|torchscript --out FILE`: a model for the car.

Writes one file that runs without multinet-view (onnxruntime or torch.jit; see
examples/car_loop.py), after checking it against PyTorch on real moments (max abs difference
<= 1e-4) and timing both at batch 1. An MTL checkpoint exports its whole group (one network
per mode, in one file). The report is printed and written beside the file as FILE.json.
With `--int8` (onnx) the file is statically quantized int8 for cars with int8 runtimes,
calibrated on the runs and written only if it passes the accuracy gate against fp32
(`multinet.quantize`; docs/PERFORMANCE.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from viewer.commands import CommandError

HELP = "export a trained model as ONNX or TorchScript for a car, checked against PyTorch"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", type=Path, metavar="CKPT",
                   help="a checkpoint (.safetensors) in a models/ folder; MTL: any member")
    p.add_argument("--format", choices=["onnx", "torchscript"], default="onnx",
                   help="onnx (onnxruntime, the 'export' extra) or torchscript (torch.jit)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="output file (default: beside CKPT, .onnx or .pt)")
    p.add_argument("--runs", type=Path, nargs="*", default=None, metavar="RUN",
                   help="run files or folders for the parity check (default: the workspace's "
                        "runs/ next to models/, else the runs the model was trained on)")
    p.add_argument("--moments", type=int, default=32, help="moments in the parity check (32)")
    p.add_argument("--repeats", type=int, default=200, help="timed batch-1 calls (200)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all)")
    p.add_argument("--int8", action="store_true",
                   help="onnx only: statically quantized int8 (QDQ, per channel) for cars with "
                        "int8 runtimes, calibrated on --runs and written only if it passes the "
                        "accuracy gate against fp32 on their validation split")


def parity_runs(args: argparse.Namespace, meta: dict) -> list[Path]:
    """Runs for the parity check: --runs, else WORKSPACE/runs, else the training runs."""
    from multinet.runs import list_runs

    if args.runs:
        found: list[Path] = []
        for p in args.runs:
            if p.is_dir():
                found += list_runs(p)
            elif p.is_file():
                found.append(p)
            else:
                raise CommandError(f"--runs: no such file or folder {p}")
        if not found:
            raise CommandError(f"--runs: no run files (*.h5) in {', '.join(map(str, args.runs))}")
        return found
    folder = args.checkpoint.resolve().parent.parent / "runs"
    if folder.is_dir() and list_runs(folder):
        return list_runs(folder)
    trained = meta.get("train_config", {}).get("runs", [])
    return [Path(r) for r in trained if Path(r).is_file()]


def run(args: argparse.Namespace) -> int:
    import torch

    from multinet.checkpoints import CheckpointError
    from multinet.export_model import ExportError, export_model, model_for_checkpoint
    from multinet.moments import MomentError
    from viewer.progress import report

    if args.moments < 1 or args.repeats < 1:
        raise CommandError("--moments and --repeats must be at least 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.int8 and args.format != "onnx":
        raise CommandError("--int8 is for --format onnx (onnxruntime's int8 kernels)")
    suffix = (".int8.onnx" if args.int8 else ".onnx") if args.format == "onnx" else ".pt"
    out = args.out or args.checkpoint.with_suffix(suffix)
    try:
        info = model_for_checkpoint(args.checkpoint)
        runs = parity_runs(args, info.meta)
        if not runs and not args.int8:
            print("note: no run files found; the parity check uses random inputs")
        report(0.1, f"exporting {info.name} as {args.format}{' int8' if args.int8 else ''}")
        if args.int8:
            from multinet.quantize import export_int8

            summary = export_int8(info, out, runs, repeats=args.repeats)
        else:
            summary = export_model(info, out, args.format, runs=runs, moments=args.moments,
                                   repeats=args.repeats).to_dict()
    except (CheckpointError, ExportError, MomentError, OSError) as e:
        raise CommandError(str(e)) from None
    sidecar = out.with_name(out.name + ".json")
    from multinet.checkpoints import write_atomic

    write_atomic(sidecar, json.dumps(summary, indent=1).encode())
    print(format_int8_report(summary) if args.int8 else format_report(summary))
    keys = ("latency_ms", "pytorch_latency_ms") + (() if args.int8 else ("parity_max_abs",))
    report(1.0, "exported", path=str(out), report=str(sidecar), **{k: summary[k] for k in keys})
    return 0


def format_int8_report(r: dict) -> str:
    g = r["gate"]
    ratio = r["pytorch_latency_ms"] / r["latency_ms"] if r["latency_ms"] else float("nan")
    return "\n".join([
        f"exported {r['name']} ({r['kind']}, modes {', '.join(r['modes'])}) as onnx int8: "
        f"{r['path']} ({r['bytes'] / 1e6:.1f} MB)",
        f"  gate     {g['reason']} (calibrated on {g['calibration_moments']} moments; worst "
        f"|int8 - fp32| of the 10th steer/motor {g['max_abs']:.3g})",
        f"  latency  batch 1, median: int8 {r['latency_ms']:.2f} ms, pytorch eager "
        f"{r['pytorch_latency_ms']:.2f} ms ({ratio:.2f}x), {r['threads']} threads",
    ])


def format_report(r: dict) -> str:
    ratio = r["pytorch_latency_ms"] / r["latency_ms"] if r["latency_ms"] else float("nan")
    return "\n".join([
        f"exported {r['name']} ({r['kind']}, modes {', '.join(r['modes'])}) as {r['format']}: "
        f"{r['path']} ({r['bytes'] / 1e6:.1f} MB)",
        f"  parity   max |exported - pytorch| = {r['parity_max_abs']:.2e} on "
        f"{r['parity_moments']} {r['parity_source']} (tolerance {r['tolerance']:g}): "
        f"{'ok' if r['ok'] else 'FAILED'}",
        f"  latency  batch 1, median: {r['format']} {r['latency_ms']:.2f} ms, pytorch eager "
        f"{r['pytorch_latency_ms']:.2f} ms ({ratio:.2f}x), {r['threads']} threads",
        f"  input    images (1, 12, 94, 168) float32, mode (1,) int64 index into {r['modes']}; "
        "output (1, 20): actuate [9] steer, [19] motor",
    ])
