"""Training throughput (moments/s) of MultiNet at batch 64 against an eager NCHW fp32 baseline.

Variants, interleaved in one process so that load from other work hits all alike:
  baseline        eager NCHW fp32 (the network as written, contiguous inputs)
  channels_last   the trainer's default memory format
  channels_last+bf16   bf16 autocast (fast only where the CPU has AMX / avx512_bf16)
Each step is the trainer's own `train_step` (Adadelta, MSE over 20 outputs, clip 1.0) on a
fixed synthetic batch, so this measures the network, not the data. With `--runs` it also
times real batches from MomentDataset (JPEG decode included). Goal on 2 cores: >= 180/s.

    python benchmarks/train_bench.py [--threads 2] [--steps 10] [--runs sample_data/runs/*.h5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import torch

from multinet.modes import BEHAVIORAL_NAMES
from multinet.nets import NetConfig, build_net, mode_tensor
from multinet.train import Member, ModeMap, TrainConfig, train_step


def _member(channels_last: bool) -> Member:
    torch.manual_seed(0)
    net = build_net(NetConfig())
    if channels_last:
        net = net.to(memory_format=torch.channels_last)
    return Member("bench", None, net, torch.optim.Adadelta(net.parameters()), [])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=10, help="timed steps per variant")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--runs", nargs="*", type=Path, default=[])
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    b = args.batch_size
    g = torch.Generator().manual_seed(0)
    index = torch.arange(b) % 3
    batch = {"images": torch.rand(b, 12, 94, 168, generator=g) - 0.5,
             "mode_index": index, "mode": mode_tensor(index, 3),
             "targets": torch.rand(b, 20, generator=g)}
    mode_map = ModeMap(BEHAVIORAL_NAMES)
    base = TrainConfig(save=False)
    variants = {
        "baseline": (_member(False), replace(base, channels_last=False)),
        "channels_last": (_member(True), base),
        "channels_last+bf16": (_member(True), replace(base, amp="bf16")),
    }
    dev = torch.device("cpu")
    for member, config in variants.values():
        for _ in range(2):
            train_step(member, batch, dev, config, mode_map)
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.steps):
        for k, (member, config) in variants.items():
            t = time.perf_counter()
            train_step(member, batch, dev, config, mode_map)
            times[k].append(time.perf_counter() - t)
    ref = b / statistics.median(times["baseline"])
    print(f"train step, batch {b}, {args.threads} threads, {args.steps} interleaved steps each")
    for k, ts in times.items():
        rate = b / statistics.median(ts)
        print(f"  {k:20s} {rate:7.1f} moments/s  ({statistics.median(ts) * 1e3:7.1f} ms/step)"
              f"  x{rate / ref:.2f}")
    if args.runs:
        from multinet.moments import MomentDataset

        ds = MomentDataset(args.runs, split="train")
        order = torch.randperm(len(ds), generator=g).tolist()
        t = time.perf_counter()
        n = 0
        for i in range(0, min(len(order), b * args.steps), b):
            ds.batch(order[i:i + b])
            n += len(order[i:i + b])
        rate = n / (time.perf_counter() - t)
        print(f"  data: MomentDataset.batch, random moments: {rate:.0f} moments/s "
              f"({len(ds)} training moments in {len(args.runs)} runs)")


if __name__ == "__main__":
    main()
