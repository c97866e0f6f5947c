"""Batch-1 inference latency of Z2Color (MultiNet) against a plain eager NCHW fp32 baseline.

Variants, measured interleaved in the same process (so load from other work hits all alike):
  baseline   eager, NCHW, fp32, torch.no_grad
  fast       the shipped path: channels_last + inference_mode (multinet.nets.prepare_for_inference)
  fast+bf16  the same under bf16 autocast (pays off only where the CPU has AMX / avx512_bf16)
Prints median ms per call and the ratio to the baseline. Goal on 2 cores: <= 2.5 ms (>= 400 Hz).

    python benchmarks/nets_bench.py [--threads 2] [--iters 200]
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable

import torch

from multinet.nets import NetConfig, build_net, mode_tensor, prepare_for_inference


def _time(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) * 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--iters", type=int, default=200)
    p.add_argument("--kind", default="multinet")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    net = build_net(NetConfig(kind=args.kind)).eval()
    fast = prepare_for_inference(copy.deepcopy(net))
    x = torch.rand(1, 12, 94, 168) - 0.5
    xc = x.contiguous(memory_format=torch.channels_last)
    m = mode_tensor(torch.tensor([1]), 3)

    def baseline() -> None:
        with torch.no_grad():
            net(x, m)

    def shipped() -> None:
        with torch.inference_mode():
            fast(xc, m)

    def bf16() -> None:
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            fast(xc, m)

    variants = {"baseline": baseline, "fast": shipped, "fast+bf16": bf16}
    for fn in variants.values():  # warm-up: oneDNN picks and caches kernels
        for _ in range(20):
            fn()
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.iters):
        for k, fn in variants.items():
            times[k].append(_time(fn))
    base = statistics.median(times["baseline"])
    flags = open("/proc/cpuinfo").read() if __import__("os").path.exists("/proc/cpuinfo") else ""
    amx = "amx_bf16" in flags
    print(f"{args.kind}, batch 1, {args.threads} threads, {args.iters} interleaved iterations, "
          f"AMX {'yes' if amx else 'no'}, avx512_bf16 {'yes' if 'avx512_bf16' in flags else 'no'}")
    for k, ts in times.items():
        med = statistics.median(ts)
        print(f"  {k:10s} median {med:7.3f} ms  ({1e3 / med:6.0f} Hz)  "
              f"p90 {sorted(ts)[int(0.9 * len(ts))]:7.3f} ms  speed-up x{base / med:.2f}")


if __name__ == "__main__":
    main()
