"""Prediction throughput against the machine's sgemm roofline: PyTorch fp32, onnxruntime fp32, int8.

Measured in one process, interleaved, on the sample MultiNet and real moments of a sample run:

  roofline          sgemm GFLOP/s / forward FLOPs per moment (the fp32 ceiling)
  pytorch fp32      the server's Predictor, batch B (channels_last, inference_mode)
  onnxruntime fp32  the exported driver (multinet.export_model), batch B
  onnxruntime int8  the gated int8 driver (multinet.quantize), batch B and batch 1

Each is printed as moments/s and as a ratio to the roofline (int8 may pass 1: its ceiling is
the int8 kernels', not sgemm's). With --gate it also prints the accuracy gate's figures for
every sample model (calibration and gate take a minute or two each).

    python benchmarks/predict_roofline.py [--threads 2] [--batch 64] [--repeats 5] [--gate]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from roofline import forward_flops, interleaved, sgemm_gflops  # noqa: E402

from multinet.checkpoints import list_models, load_predictor  # noqa: E402
from multinet.export_model import driving_graph, export_metadata, to_onnx_bytes  # noqa: E402
from multinet.predict import moment_config  # noqa: E402
from multinet.quantize import OnnxPredictor, calibrate_and_quantize, gate  # noqa: E402
from viewer.workspace import sample_data_dir  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--gate", action="store_true", help="also the gate's figures per model")
    args = p.parse_args()
    logging.disable(logging.WARNING)  # onnxruntime.quantization's per-tensor notes
    torch.set_num_threads(args.threads)
    sample = sample_data_dir()
    runs = sorted((sample / "runs").glob("*.h5"))
    models = list_models(sample / "models")
    info = next(m for m in models if m.kind == "multinet")
    config = moment_config(info.meta)

    fp32_onnx = to_onnx_bytes(driving_graph(info), export_metadata(info, "onnx"))
    _, int8_onnx, n_cal = calibrate_and_quantize(info, runs, config)
    engines = {
        "pytorch fp32": load_predictor(info),
        "onnxruntime fp32": OnnxPredictor(fp32_onnx, info.modes, threads=args.threads),
        "onnxruntime int8": OnnxPredictor(int8_onnx, info.modes, threads=args.threads),
    }
    from multinet.export_model import real_moments

    images, modes = real_moments(info, runs[:1], args.batch)  # (B, 12, 94, 168), (B,)
    b = images.shape[0]
    calls = {name: (lambda e=e: e(images, modes)) for name, e in engines.items()}
    calls["onnxruntime int8, batch 1"] = lambda: engines["onnxruntime int8"](images[:1],
                                                                            modes[:1])
    gflops = sgemm_gflops()
    flops = forward_flops()
    seconds = interleaved(calls, args.repeats)
    gflops = (gflops + sgemm_gflops()) / 2  # before and after: the load may change meanwhile
    roof = gflops * 1e9 / flops
    print(f"sgemm {gflops:.1f} GFLOP/s ({args.threads} threads); Z2Color forward "
          f"{flops / 1e6:.0f} MFLOP/moment -> fp32 roofline {roof:.0f} moments/s")
    for name, s in seconds.items():
        n = 1 if name.endswith("batch 1") else b
        rate = n / s
        print(f"  {name:28s} {rate:7.1f} moments/s  x{rate / roof:.2f} of the roofline  "
              f"x{rate / (b / seconds['pytorch fp32']):.2f} of pytorch fp32")
    print(f"  (batch {b}, {args.repeats} interleaved repeats; int8 calibrated on {n_cal} moments)")
    if args.gate:
        for model in models:
            if model.error is not None:
                continue
            cfg = moment_config(model.meta)
            _, q, n = calibrate_and_quantize(model, runs, cfg)
            r = gate(load_predictor(model), OnnxPredictor(q, model.modes), model, runs, cfg,
                     calibration_moments=n)
            print(f"gate {model.name}: {'passed' if r.passed else 'FAILED'}; within 0.01 on "
                  f"{r.within_share:.1%} of {r.moments}, worst {r.max_abs:.4f}; losses "
                  + json.dumps({k: {"fp32": round(v["fp32"], 6), "int8": round(v["int8"], 6),
                                    "rel": round(v["rel"], 4)}
                                for k, v in r.losses.items() if v["fp32"] is not None}))


if __name__ == "__main__":
    main()
