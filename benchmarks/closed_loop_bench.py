"""Closed-loop speed: simulated seconds per wall second with a network driving.

Measured in one process, one after the other:
  baseline   the same drive with a constant policy (render, safety driver, run file; no network)
  network    a Z2Color MultiNet driving (a saved model with --model, else a fresh one: same cost)
  net only   the network's batch-1 forward alone, as moments per second

The ratio network/baseline shows what the network costs in the loop. CPU-time figures are
printed beside wall time: on a shared machine wall time depends on the neighbours, CPU time less.

    python benchmarks/closed_loop_bench.py --seconds 20
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch


def _drive(policy: object, seconds: float, out: Path, name: str) -> tuple[float, float]:
    from multinet.sim import World, drive_autonomous

    world = World.generate(0, "day")
    wall, cpu = time.perf_counter(), time.process_time()
    drive_autonomous(world, policy, 0, seconds=seconds, out_path=out, seed=0, start_s=0.0,
                     jpeg_quality=60, overwrite=True, policy_name=name)
    return time.perf_counter() - wall, time.process_time() - cpu


def _net_only(policy: object, n: int) -> tuple[float, float]:
    x = torch.rand(12, 94, 168) - 0.5
    for _ in range(5):
        policy(x, 0)
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        policy(x, 0)
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    """Closed-loop speed: simulated seconds per wall second with a network driving."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per drive")
    p.add_argument("--model", type=Path, default=None, help="a checkpoint (.safetensors)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1: the sim's default)")
    args = p.parse_args()
    from multinet.checkpoints import Predictor, load_predictor
    from multinet.export_model import model_for_checkpoint
    from multinet.nets import NetConfig, build_net
    from multinet.sim import ConstantPolicy

    torch.set_num_threads(args.threads)
    if args.model:
        predictor = load_predictor(model_for_checkpoint(args.model))
    else:
        torch.manual_seed(0)
        predictor = Predictor("fresh", "multinet", {0: build_net(NetConfig())},
                              ["direct", "follow", "furtive"])
    net = predictor.as_policy()
    with tempfile.TemporaryDirectory() as tmp:
        base = _drive(ConstantPolicy(0.5, 0.6), args.seconds, Path(tmp) / "b.h5", "constant")
        drive = _drive(net, args.seconds, Path(tmp) / "n.h5", predictor.name)
    frames = round(args.seconds * 30)
    only = _net_only(net, frames)
    s = args.seconds
    print(f"closed loop, {s:g} simulated s ({frames} frames), torch threads {args.threads}, "
          f"{torch.get_num_threads()} in use")
    print(f"  baseline (constant policy): {s / base[0]:6.1f}x real time wall, "
          f"{s / base[1]:6.1f}x per CPU second")
    print(f"  network driving:            {s / drive[0]:6.1f}x real time wall, "
          f"{s / drive[1]:6.1f}x per CPU second")
    print(f"  network alone, batch 1:     {frames / only[0]:6.0f} moments/s wall "
          f"({only[0] / frames * 1e3:.2f} ms each), {frames / only[1]:6.0f} per CPU second")
    print(f"  ratio network / baseline (wall): {base[0] / drive[0]:.2f}")


if __name__ == "__main__":
    main()
