"""Training throughput against the machine's sgemm roofline (3 x forward FLOPs per sample).

In one process, interleaved where they can be:

  roofline            sgemm GFLOP/s / (3 x Z2Color's forward FLOPs), samples/s; also the FLOPs
                      of forward + backward as counted (conv1 needs no input gradient: ~2.1x)
  step variants       the trainer's own `train_step` on a fixed batch (the network alone):
                      NCHW, channels_last (the default), channels_last + bf16 autocast, and
                      1 vs all torch threads
  the trainer         `multinet.train.train` on sample runs for a few hundred moments, timed
                      between its step events: data loading inline (num_workers 0) or in a
                      worker process, off the critical path (num_workers 1)

    python benchmarks/train_roofline.py [--steps 8] [--batch 64] [--moments 640] [--device cpu]

--device cuda runs the same on a GPU (bf16 autocast is then the fast variant); the roofline
is still the CPU's sgemm unless the device is cuda, where it is torch's cuda sgemm.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from roofline import forward_flops, interleaved, train_step_flops  # noqa: E402

from multinet.modes import BEHAVIORAL_NAMES  # noqa: E402
from multinet.nets import NetConfig, build_net, mode_tensor  # noqa: E402
from multinet.train import Member, ModeMap, TrainConfig, train, train_step  # noqa: E402
from viewer.workspace import sample_data_dir  # noqa: E402


def sgemm(device: torch.device, n: int = 2048, repeats: int = 10) -> float:
    """GFLOP/s of an n x n fp32 matmul on `device`."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def mm() -> None:
        a @ b
        sync()

    return 2 * n**3 / interleaved({"mm": mm}, repeats)["mm"] / 1e9


def _member(channels_last: bool, device: torch.device) -> Member:
    torch.manual_seed(0)
    net = build_net(NetConfig()).to(device)
    if channels_last:
        net = net.to(memory_format=torch.channels_last)
    return Member("bench", None, net, torch.optim.Adadelta(net.parameters()), [])


def step_variants(device: torch.device, b: int, steps: int, threads: int) -> dict[str, float]:
    """samples/s of train_step per variant (the network alone, a fixed batch)."""
    g = torch.Generator().manual_seed(0)
    index = torch.arange(b) % 3
    batch = {"images": torch.rand(b, 12, 94, 168, generator=g) - 0.5, "mode_index": index,
             "mode": mode_tensor(index, 3), "targets": torch.rand(b, 20, generator=g)}
    mode_map, base = ModeMap(BEHAVIORAL_NAMES), TrainConfig(save=False)
    variants = {
        "NCHW fp32": (_member(False, device), replace(base, channels_last=False)),
        "channels_last fp32": (_member(True, device), base),
        "channels_last bf16": (_member(True, device), replace(base, amp="bf16")),
    }
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def call(member: Member, config: TrainConfig, n_threads: int | None = None):  # noqa: ANN202
        def run() -> None:
            if n_threads:
                torch.set_num_threads(n_threads)
            train_step(member, batch, device, config, mode_map)
            sync()
            torch.set_num_threads(threads)
        return run

    fns = {k: call(m, c) for k, (m, c) in variants.items()}
    if device.type == "cpu" and threads > 1:
        m, c = variants["channels_last fp32"]
        fns["channels_last fp32, 1 thread"] = call(m, c, 1)
    return {k: b / s for k, s in interleaved(fns, steps).items()}


def trainer_rate(runs: list[Path], config: TrainConfig) -> float:
    """samples/s of the real trainer, between its first and last step events (no validation,
    no start-up: the steady state)."""
    times: list[float] = []

    def on_event(event: dict) -> None:
        if event.get("type") == "step":
            times.append(time.perf_counter())

    train(replace(config, runs=tuple(map(str, runs))), on_event)
    if len(times) < 2:
        raise SystemExit("the trainer made fewer than 2 steps: give more --moments")
    return (len(times) - 1) * config.batch_size / (times[-1] - times[0])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=8, help="timed steps per step variant")
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--moments", type=int, default=640, help="moments the trainer trains on")
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    fwd, counted = forward_flops(), train_step_flops()
    before = sgemm(device)
    steps = step_variants(device, args.batch, args.steps, args.threads)
    gflops = (before + sgemm(device)) / 2  # before and after: other load may change meanwhile
    roof = gflops * 1e9 / (3 * fwd)
    print(f"{device}: sgemm {gflops:.1f} GFLOP/s ({args.threads} threads); Z2Color forward "
          f"{fwd / 1e6:.0f} MFLOP, forward+backward counted {counted / 1e6:.0f} MFLOP "
          f"({counted / fwd:.2f}x)")
    print(f"  roofline (3x forward): {roof:.1f} samples/s; with the counted FLOPs "
          f"{gflops * 1e9 / counted:.1f} samples/s")
    for name, rate in steps.items():
        print(f"  train_step {name:30s} {rate:7.1f} samples/s  x{rate / roof:.2f} of the roofline")
    runs = sorted((sample_data_dir() / "runs").glob("*.h5"))
    base = TrainConfig(save=False, epochs=1, batch_size=args.batch, device=args.device,
                       moments_per_epoch=args.moments, threads=args.threads)
    for workers in (0, 1):
        before = sgemm(device)  # around each trainer run: the load moves within minutes
        rate = trainer_rate(runs, replace(base, num_workers=workers))
        local = (before + sgemm(device)) / 2 * 1e9 / (3 * fwd)
        name = f"num_workers {workers} ({'inline data' if not workers else 'data off the path'})"
        print(f"  trainer    {name:30s} {rate:7.1f} samples/s  x{rate / local:.2f} of the roofline"
              f" ({local:.1f} samples/s, sgemm measured around it)")
    print(f"  (batch {args.batch}, {args.steps} interleaved steps per variant; the trainer on "
          f"{args.moments} moments of {len(runs)} sample runs)")


if __name__ == "__main__":
    main()
