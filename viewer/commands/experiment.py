"""`multinet-view experiment WORKSPACE --trials 8 --epochs 24`: the paper's MultiNet vs MTL.

Results go to WORKSPACE/results/<name>/ as JSON, CSV and PNG plots (see multinet.experiment).
"""

from __future__ import annotations

import argparse
import math

from viewer.commands import CommandError
from viewer.commands.train import add_data_arguments, train_config_from
from viewer.names import FileName

HELP = "MultiNet against one MTL network per mode over seeded trials: mean, 95%% CI, dLoss%%"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_data_arguments(p)
    p.add_argument("--trials", type=int, default=8, help="trials (seeds) per kind (default 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first trial")
    p.add_argument("--baselines", default="mtl",
                   help="kinds to compare MultiNet with: mtl, branched or mtl,branched")
    p.add_argument("--jobs", type=int, default=1, help="trials in parallel processes (1)")
    p.add_argument("--name", type=FileName, default="experiment",
                   help="results/<name>/ (default experiment)")


def _fmt(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.5f}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.experiment import ExperimentConfig, run_experiment
    from multinet.moments import MomentError
    from multinet.train import TrainError

    kinds = ("multinet", *[k.strip() for k in args.baselines.split(",") if k.strip()])
    if any(k not in ("mtl", "branched") for k in kinds[1:]):
        raise CommandError(f"--baselines {args.baselines!r}: choose from mtl, branched")
    try:
        config = ExperimentConfig(
            out_dir=str(args.workspace / "results" / args.name),
            train=train_config_from(args, save=False), trials=args.trials, kinds=kinds,
            base_seed=args.seed, jobs=args.jobs)
    except ValueError as e:
        raise CommandError(str(e)) from None
    bar: tqdm | None = None

    def on_event(e: dict) -> None:
        nonlocal bar
        if e["type"] == "start":
            bar = tqdm(total=e["jobs"], initial=e["done"], unit="training", dynamic_ncols=True,
                       desc=f"{e['trials']} trials x {', '.join(e['kinds'])}")
        elif e["type"] == "trial" and bar is not None:
            bar.update(1)
            bar.write(f"trial {e['trial']} {e['kind']}: final val loss {_fmt(e['val_loss'])} "
                      f"({e['seconds']:.0f} s)")

    try:
        summary = run_experiment(config, on_event)
    except (TrainError, MomentError) as e:
        raise CommandError(str(e)) from None
    finally:
        if bar is not None:
            bar.close()
    print(summary_text(summary, config.out_dir))
    return 0


def summary_text(summary: dict, out_dir: str) -> str:
    p = summary["parameters"]
    lines = [f"\nparameters: MultiNet {p['multinet']:,}; MTL {p['mtl_all']:,} "
             f"({p['n_modes']} x {p['mtl_one']:,}); branched {p['branched']:,}",
             f"final epoch ({summary['epochs']}), validation loss mean [95% CI] over "
             f"{summary['config']['trials']} trials:"]
    for base, per_mode in summary["delta"].items():
        lines.append(f"  {'mode':10s} {'MultiNet':>28s} {base:>28s}   dLoss%   overlap")
        for m, d in per_mode.items():
            a, b = d["multinet"], d["baseline"]
            lines.append(
                f"  {m:10s} {_fmt(a[0])} [{_fmt(a[1])}, {_fmt(a[2])}] "
                f"{_fmt(b[0])} [{_fmt(b[1])}, {_fmt(b[2])}] {d['delta_loss_percent']:+8.1f}   "
                f"{d['intervals_overlap']}")
    lines.append(f"results in {out_dir}/ (experiment.json, curves.csv, trials.csv, delta.csv, "
                 "loss_*.png)")
    return "\n".join(lines)
