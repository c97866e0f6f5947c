"""`multinet-view experiment WORKSPACE --preset cpu|paper|smoke`: the paper's experiment.

MultiNet against MTL over seeded trials (validation loss per mode, ΔLoss%, 95% CIs), then, with
a route set, every trial's model drives it (autonomy % per mode, the paper's Table 3) and the
correlation of validation loss with autonomy per mode. Results go to WORKSPACE/results/<name>/
as JSON, CSV and PNG (multinet.experiment, multinet.experiment_loop); drives to
WORKSPACE/runs/drives/<name>/ as runs.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from functools import partial
from pathlib import Path

from viewer.commands import CommandError
from viewer.commands.drive_eval import run_name
from viewer.commands.train import add_data_arguments, train_config_from
from viewer.names import FileName

HELP = ("MultiNet against one MTL network per mode over seeded trials: mean, 95%% CI, "
        "dLoss%%, autonomy %% in closed loop")
# what each preset sets (a flag given on the command line wins). cpu fits about 60 minutes on
# 2 cores: 3 trials (not 8), 4 epochs (not 24) of 2000 moments per network, and the short
# route set (4 routes x 15 s per mode, not bench's 8 x 60 s); docs/CLOSED_LOOP.md
PRESETS: dict[str, dict] = {
    "smoke": {"trials": 2, "epochs": 1, "moments_per_epoch": 64, "route_set": "smoke",
              "references": "constant"},
    "cpu": {"trials": 3, "epochs": 4, "moments_per_epoch": 2000, "route_set": "short",
            "references": "constant,expert"},
    "paper": {"trials": 8, "epochs": 24, "moments_per_epoch": None, "route_set": "bench",
              "references": "constant,expert"},
}
DEFAULTS = {"trials": 8, "epochs": 24, "moments_per_epoch": None, "route_set": None,
            "references": ""}  # without --preset: the offline experiment alone


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_data_arguments(p)
    p.set_defaults(epochs=None, moments_per_epoch=None)  # None: the preset's (or 24, all)
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="smoke (a minute: the plumbing), cpu (about 60 min on 2 cores: 3 "
                        "trials x 4 epochs, short routes), paper (8 trials x 24 epochs, the "
                        "bench routes: a GPU or many machines); flags given win")
    p.add_argument("--trials", type=int, default=None, help="trials (seeds) per kind (8)")
    p.add_argument("--route-set", default=None, metavar="NAME",
                   help="drive every trial's model on this route set (bench, short, smoke)")
    p.add_argument("--references", default=None, metavar="NAMES",
                   help="reference drivers on the same routes: constant, expert")
    p.add_argument("--seed", type=int, default=0, help="seed of the first trial")
    p.add_argument("--baselines", default="mtl",
                   help="kinds to compare MultiNet with: mtl, branched or mtl,branched")
    p.add_argument("--jobs", type=int, default=1, help="trials in parallel processes (1)")
    p.add_argument("--name", type=FileName, default="experiment",
                   help="results/<name>/ (default experiment)")
    from viewer.cluster import add_ray_argument

    add_ray_argument(p)


def _fmt(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.5f}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.experiment import ExperimentConfig, run_experiment
    from multinet.moments import MomentError
    from multinet.train import TrainError
    from viewer.cluster import absolute_workspace, maybe_cluster

    absolute_workspace(args)  # only with --ray
    kinds = ("multinet", *[k.strip() for k in args.baselines.split(",") if k.strip()])
    if any(k not in ("mtl", "branched") for k in kinds[1:]):
        raise CommandError(f"--baselines {args.baselines!r}: choose from mtl, branched")
    apply_preset(args)
    train = train_config_from(args, save=False)
    if args.runs is None:  # recorded data only: never the drives of an earlier experiment
        from multinet.closed_loop import DRIVE_FOLDERS

        skip = [args.workspace / "runs" / d for d in DRIVE_FOLDERS]
        runs = [Path(p) for p in train.runs if not any(Path(p).is_relative_to(s) for s in skip)]
        if not runs:
            raise CommandError(f"no recorded runs in {args.workspace / 'runs'} (drives are not "
                               "training data); record or simulate some first")
        train = replace(train, runs=tuple(str(p) for p in runs))
    try:
        config = ExperimentConfig(
            out_dir=str(args.workspace / "results" / args.name), train=train,
            trials=args.trials, kinds=kinds, base_seed=args.seed, jobs=args.jobs,
            route_set=args.route_set, references=tuple(
                r.strip() for r in args.references.split(",") if r.strip()),
            drives_dir=str(args.workspace / "runs" / "drives" / args.name))
    except ValueError as e:
        raise CommandError(str(e)) from None
    bar: tqdm | None = None

    def on_event(e: dict) -> None:
        nonlocal bar
        if e["type"] == "start":
            bar = tqdm(total=e["jobs"], initial=e["done"], unit="training", dynamic_ncols=True,
                       desc=f"{e['trials']} trials x {', '.join(e['kinds'])}")
        elif e["type"] == "drive" and e["result"] is None:  # the closed loop starts
            if bar is not None:
                bar.close()
            bar = tqdm(total=e["total"], unit="drive", dynamic_ncols=True, desc="drives")
        elif e["type"] == "drive" and bar is not None:
            bar.update(1)
        elif e["type"] == "trial" and bar is not None:
            bar.update(1)
            bar.write(f"trial {e['trial']} {e['kind']}: final val loss {_fmt(e['val_loss'])} "
                      f"({e['seconds']:.0f} s)")

    try:
        with maybe_cluster(args) as cluster:
            summary = run_experiment(config, on_event, partial(run_name, args.workspace),
                                     None if cluster is None else cluster.map)
    except (TrainError, MomentError, ValueError) as e:
        raise CommandError(str(e).splitlines()[0] if str(e) else type(e).__name__) from None
    finally:
        if bar is not None:
            bar.close()
    print(summary_text(summary, config.out_dir))
    return 0


def apply_preset(args: argparse.Namespace) -> None:
    """Fill each setting the command line left out from the preset (or the plain defaults)."""
    preset = PRESETS[args.preset] if args.preset else DEFAULTS
    for key, fallback in DEFAULTS.items():
        if getattr(args, key, None) is None:
            setattr(args, key, preset.get(key, fallback))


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
    if "autonomy" in summary:
        lines.append(f"autonomy % on {summary['route_set']['label']} (mean [95% CI] over "
                     "trials; references over routes):")
        from multinet.experiment_loop import autonomy_rows

        for row in autonomy_rows(summary)[1:]:
            mean, low, high = (math.nan if v is None else v for v in row[2:5])
            lines.append(f"  {row[0]:10s} {row[1]:8s} {mean:6.1f} [{low:6.1f}, {high:6.1f}] "
                         f"n={row[5]}")
        for m, c in summary["correlation"].items():
            r = "-" if c["r"] is None else f"{c['r']:+.2f}"
            lines.append(f"  val loss vs autonomy, {m}: r = {r} over {c['n']} models")
    lines.append(f"results in {out_dir}/ (experiment.json, curves.csv, trials.csv, delta.csv, "
                 "loss_*.png" + (", autonomy.csv, correlation.csv, table3.png, scatter.png"
                                 if "autonomy" in summary else "") + ")")
    return "\n".join(lines)
