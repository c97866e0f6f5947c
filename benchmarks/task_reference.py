"""The privileged reference per mode: val MSE / the mode's constant on held-out worlds.

    python benchmarks/task_reference.py [--train-worlds 12] [--val-worlds 4] [--seconds 60]
        [--noise 0.35]

The reference (multinet.sim.reference) is a small MLP from the simulator's state (bends
ahead, lead gap and speed, edges, obstacles, speed, offset, heading) to the 10th-step steer and
motor; what it cannot explain no camera-driven network can (docs/SIMULATOR.md).
"""

from __future__ import annotations

import argparse
import time

import torch

from multinet.sim.experts import EXPERT_NOISE
from multinet.sim.reference import reference


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--train-worlds", type=int, default=12)
    p.add_argument("--val-worlds", type=int, default=4)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--noise", type=float, default=EXPERT_NOISE)
    p.add_argument("--steps", type=int, default=1500)
    a = p.parse_args()
    torch.set_num_threads(1)  # a small MLP: more threads only contend on a shared machine
    t0 = time.perf_counter()
    train = range(100, 100 + a.train_worlds)
    val = range(900, 900 + a.val_worlds)
    results = reference(train, val, seconds=a.seconds, noise=a.noise, steps=a.steps)
    print(f"noise {a.noise}, {a.train_worlds} training worlds, {a.val_worlds} held-out worlds, "
          f"{a.seconds:g} s each")
    print("| mode | reference MSE | constant MSE | ratio | 10th steer std | 10th motor std |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in results:
        print(f"| {r.mode} | {r.mse:.6f} | {r.constant:.6f} | {r.ratio:.3f} | "
              f"{r.steer_std:.4f} | {r.motor_std:.4f} |")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
