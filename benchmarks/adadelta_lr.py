"""Why the first sample models predicted garbage: Adadelta's learning rate on a short training.

Trains one network (MultiNet, or one MTL member) on the workspace's training moments, held in
memory, for `--steps` mode-balanced batches with Adadelta at `--lr`, exactly the trainer's step
(MSE over 20 outputs, gradient norm clipped to 1.0). Every `--eval-every` steps it prints the
mean training loss since the last report, the norm of the output layer's weights (fc2), and on
a fixed validation subset the eval-mode MSE of the 10th steer and motor next to the
constant-prediction baseline (the training mean), plus the spread (std) of the predictions.

    python benchmarks/adadelta_lr.py sample_data --lr 1.0 --steps 150
    python benchmarks/adadelta_lr.py sample_data --lr 0.1 --steps 150 --json out.json

Run lrs side by side in separate processes (`--threads 1` each) on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from multinet.evaluate import MOTOR_10, STEER_10
from multinet.moments import MomentConfig, MomentDataset
from multinet.nets import NetConfig, build_net, mode_tensor
from multinet.runs import list_runs
from multinet.sampling import ModeBalancedBatchSampler

MODES = ("direct", "follow", "furtive")


def load(ds: MomentDataset, indices: list[int]) -> dict[str, torch.Tensor]:
    """All moments at once, images as uint8 (a quarter of float32's memory)."""
    return ds.batch(indices, shared=False)


def to_input(images: torch.Tensor) -> torch.Tensor:
    x = images.float().div_(255.0).sub_(0.5)  # (B, 12, 94, 168) in [-0.5, 0.5]
    return x.contiguous(memory_format=torch.channels_last)


@torch.no_grad()
def predict(net: torch.nn.Module, data: dict, batch: int = 128) -> torch.Tensor:
    net.eval()
    outs = []
    for i in range(0, len(data["targets"]), batch):
        mode = mode_tensor(data["mode_index"][i:i + batch], 3)
        outs.append(net(to_input(data["images"][i:i + batch]), mode))
    return torch.cat(outs)  # (N, 20)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("workspace", type=Path)
    p.add_argument("--lr", type=float, default=1.0)
    p.add_argument("--steps", type=int, default=150)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--kind", choices=["multinet", "mtl"], default="multinet")
    p.add_argument("--mode", choices=MODES, default="direct", help="the MTL member's mode")
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--eval-every", type=int, default=25)
    p.add_argument("--val-per-mode", type=int, default=100, help="validation moments per mode")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--output-init", choices=["net", "mean"], default="net",
                   help="mean: fc2 weights 0, bias the training targets' mean (the trainer's "
                        "--output-init mean)")
    p.add_argument("--json", type=Path, default=None, help="write the per-step record here")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    runs = list_runs(args.workspace / "runs")
    config = MomentConfig(stride=args.stride)
    train_ds = MomentDataset(runs, config, split="train", image_dtype="uint8")
    val_ds = MomentDataset(runs, config, split="val", image_dtype="uint8")
    rng = np.random.default_rng(0)
    modes = (MODES.index(args.mode),) if args.kind == "mtl" else range(3)
    val_idx = sorted(int(i) for m in modes for i in rng.choice(
        np.flatnonzero(val_ds.behavioral == m), args.val_per_mode, replace=False))
    train_idx = [int(i) for i in np.flatnonzero(np.isin(train_ds.behavioral, list(modes)))]
    t0 = time.perf_counter()
    train, val = load(train_ds, train_idx), load(val_ds, val_idx)
    print(f"loaded {len(train_idx)} training, {len(val_idx)} validation moments "
          f"in {time.perf_counter() - t0:.0f} s", flush=True)
    idx = [STEER_10, MOTOR_10]
    const = train["targets"][:, idx].mean(0)  # (2,) the training mean of the 10th steer, motor
    baseline = float((val["targets"][:, idx] - const).pow(2).mean())
    torch.manual_seed(args.seed)
    net = build_net(NetConfig(kind=args.kind)).to(memory_format=torch.channels_last)
    if args.output_init == "mean":
        with torch.no_grad():
            net.head.fc2.weight.zero_()
            net.head.fc2.bias.copy_(train["targets"].mean(0))
    opt = torch.optim.Adadelta(net.parameters(), lr=args.lr)
    sampler = ModeBalancedBatchSampler(train["mode_index"].numpy(), args.batch_size,
                                       seed=args.seed, drop_last=True)
    batches: list[list[int]] = []
    epoch = 0
    while len(batches) < args.steps:
        sampler.set_epoch(epoch)
        batches += list(sampler)
        epoch += 1
    record: dict = {"lr": args.lr, "kind": args.kind, "output_init": args.output_init,
                    "baseline": baseline, "steps": [], "evals": []}
    print(f"lr {args.lr}, output init {args.output_init}: constant-prediction val MSE "
          f"(10th steer+motor) {baseline:.5f}")
    print(f"{'step':>5s} {'train':>9s} {'|fc2.W|':>8s} {'val MSE10':>10s} {'pred std':>9s} "
          f"{'s/step':>7s}", flush=True)
    losses: list[float] = []
    t0 = time.perf_counter()
    for step, b in enumerate(batches[:args.steps], start=1):
        net.train()
        x, y = to_input(train["images"][b]), train["targets"][b]
        mode = mode_tensor(train["mode_index"][b], 3)
        opt.zero_grad(set_to_none=True)
        loss = torch.nn.functional.mse_loss(net(x, mode), y)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        losses.append(float(loss.detach()))
        record["steps"].append(losses[-1])
        if step % args.eval_every == 0 or step == args.steps:
            out = predict(net, val)
            mse = float((out[:, idx] - val["targets"][:, idx]).pow(2).mean())
            std = out[:, idx].std(0).tolist()
            fc2 = float(net.head.fc2.weight.norm())
            record["evals"].append({"step": step, "train_loss": float(np.mean(losses)),
                                    "fc2_norm": fc2, "val_mse10": mse, "pred_std": std})
            print(f"{step:5d} {np.mean(losses):9.5f} {fc2:8.3f} {mse:10.5f} "
                  f"{std[0]:4.3f}/{std[1]:4.3f} {(time.perf_counter() - t0) / step:7.2f}",
                  flush=True)
            losses = []
    if args.json:
        args.json.write_text(json.dumps(record))


if __name__ == "__main__":
    main()
