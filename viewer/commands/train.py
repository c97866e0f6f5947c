"""`multinet-view train WORKSPACE --kind multinet|mtl|branched`: train on the workspace's runs.

Checkpoints go to WORKSPACE/models/ (`<name>.safetensors`; MTL `<name>-<mode>.safetensors`),
the resume state beside them; run it again after an interruption and it goes on where it stopped
(`--fresh` starts over). `--runs NAME...` trains on some runs only (names as in the API:
file stems under WORKSPACE/runs, `sub--stem` for a subfolder's). Run as a server job, each
epoch's losses go to the job's `result.history` (viewer.progress). Under torchrun
(`torchrun --nproc-per-node 4 -m viewer.cli train ...`) it trains on several GPUs or nodes.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from viewer.commands import CommandError
from viewer.names import FileName

HISTORY_KEYS = ("epoch", "train_loss", "val_loss", "val_loss_per_mode")  # job result.history

HELP = "train MultiNet, the MTL networks (one per mode) or the branched net on a workspace"


def add_data_arguments(p: argparse.ArgumentParser) -> None:
    """Flags shared with `experiment`: data moments, batches, device (TrainConfig fields)."""
    p.add_argument("workspace", type=Path, metavar="WORKSPACE", help="folder with runs/")
    p.add_argument("--runs", nargs="+", default=None, metavar="NAME",
                   help="train on these runs only (names as listed: stem, sub--stem; "
                        "default all)")
    p.add_argument("--epochs", type=int, default=24, help="epochs (default 24, as the paper)")
    p.add_argument("--batch-size", type=int, default=64, help="moments per batch (default 64)")
    p.add_argument("--optimizer", choices=["adadelta", "adamw"], default="adadelta",
                   help="adadelta (default, the paper's) or adamw (docs/TRAINING.md)")
    p.add_argument("--lr", type=float, default=None,
                   help="learning rate (default: 1.0 for adadelta, the paper's; 1e-3 for adamw)")
    p.add_argument("--schedule", choices=["constant", "cosine"], default=None,
                   help="learning rate over the steps: constant (adadelta's default) or cosine "
                        "(adamw's default: warm-up, then cosine decay to 0)")
    p.add_argument("--warmup", type=float, default=0.05,
                   help="warm-up share of all steps with --schedule cosine (default 0.05)")
    p.add_argument("--weight-decay", type=float, default=0.01, help="AdamW's (default 0.01)")
    p.add_argument("--target-scaling", choices=["none", "zscore"], default="none",
                   help="zscore: learn per-output z-scores of the training split, undone at "
                        "prediction (default none, the paper's)")
    p.add_argument("--output-init", choices=["net", "mean"], default="net",
                   help="output layer start: net (its own init, default) or mean (zero "
                        "weights, bias = the training targets' mean; the sample uses it)")
    p.add_argument("--moments-per-epoch", type=int, default=None,
                   help="moments each network sees per epoch (default: the training split size)")
    p.add_argument("--modes", default="direct,follow,furtive",
                   help="behavioral modes to train on, comma-separated (default all three)")
    p.add_argument("--stride", type=int, default=1, help="frames between predicted steps")
    p.add_argument("--flip", action="store_true", help="add mirrored moments to training")
    p.add_argument("--val-fraction", type=float, default=0.1, help="validation share (0.1)")
    p.add_argument("--segment-frames", type=int, default=300, help="split unit in frames (300)")
    p.add_argument("--split-seed", type=int, default=0, help="seed of the train/val split")
    p.add_argument("--operation-modes", default="expert,correctional",
                   help="whose driving to learn from (default expert,correctional)")
    p.add_argument("--device", default="auto", help="auto (cuda if present), cpu, cuda, cuda:1")
    p.add_argument("--threads", type=int, default=None,
                   help="CPU threads (default: OMP_NUM_THREADS when set, else all cores)")
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes (0)")
    p.add_argument("--amp", choices=["off", "bf16"], default="off", help="bf16 autocast")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_data_arguments(p)
    p.add_argument("--kind", choices=["multinet", "mtl", "branched"], default="multinet")
    p.add_argument("--name", type=FileName, default=None,
                   help="checkpoint name (default: the kind)")
    p.add_argument("--seed", type=int, default=0, help="seed of initialisation and batches")
    p.add_argument("--fresh", action="store_true", help="ignore a saved state; start over")
    p.add_argument("--fine-tune", type=FileName, default=None, metavar="MODEL",
                   help="start from MODEL's weights (same kind and modes) instead of a fresh "
                        "init: DAgger's retraining of the model that drove")
    p.add_argument("--fp16", action="store_true", help="store checkpoints as float16 (half size)")
    p.add_argument("--keep", choices=["last", "best"], default="last",
                   help="last: the last epoch's weights (default); best: each network's epoch "
                        "of lowest validation loss (MTL: its own mode's)")
    p.add_argument("--save-every", type=int, default=100, help="steps between resume saves")
    p.add_argument("--discard-state", action="store_true",
                   help="delete the resume state when training completes")


def workspace_runs(workspace: Path, names: Sequence[str] | None = None) -> list[Path]:
    """The run files of WORKSPACE/runs (or of WORKSPACE itself when it has no runs/).

    `names` picks some by run name, as the API names them (`viewer.workspace.Workspace.
    run_index`): the file stem, `sub--stem` for a run in a subfolder. An unknown name is a
    CommandError listing the names there are.
    """
    from multinet.runs import list_runs
    from viewer.workspace import SUBFOLDER_JOIN

    if not workspace.is_dir():
        raise CommandError(f"no such workspace folder: {workspace}")
    folder = workspace / "runs" if (workspace / "runs").is_dir() else workspace
    runs = list_runs(folder)
    if not runs:
        raise CommandError(f"no run files (*.h5) in {folder}; record or simulate some first")
    if not names:
        return _skip_unreadable(runs, folder)
    index = {SUBFOLDER_JOIN.join(p.relative_to(folder).with_suffix("").parts): p for p in runs}
    unknown = [n for n in names if n not in index]
    if unknown:
        known = sorted(index)
        shown = ", ".join(known[:12]) + (f" (+{len(known) - 12} more)" if len(known) > 12 else "")
        raise CommandError(f"--runs: no run named {unknown[0]!r} in {folder}; runs: {shown}")
    return [index[n] for n in dict.fromkeys(names)]


def _skip_unreadable(runs: list[Path], folder: Path) -> list[Path]:
    """All the workspace's runs but those the reader refuses, each skipped with one line.

    Runs named with --runs are not skipped: a run a person asked for and cannot have is an error.
    """
    from multinet.runs import readable_runs

    good, bad = readable_runs(runs)
    for path, reason in bad:
        print(f"multinet-view: skipped {path.relative_to(folder)}: {reason}", file=sys.stderr)
    if not good:
        raise CommandError(f"no readable run files in {folder} (all {len(bad)} were skipped)")
    return good


def train_config_from(args: argparse.Namespace, **fields: object):  # noqa: ANN201
    """A TrainConfig from the shared flags; bad values become one-line CommandErrors."""
    from multinet.moments import MomentConfig
    from multinet.train import TrainConfig

    try:
        moments = MomentConfig(
            stride=args.stride, flip=args.flip, val_fraction=args.val_fraction,
            segment_frames=args.segment_frames, split_seed=args.split_seed,
            operation_modes=tuple(m.strip() for m in args.operation_modes.split(",")))
        return TrainConfig(
            runs=tuple(str(p) for p in workspace_runs(args.workspace, args.runs)),
            moments=moments, output_init=args.output_init, **recipe_fields(args),
            mode_names=tuple(m.strip() for m in args.modes.split(",") if m.strip()),
            epochs=args.epochs, batch_size=args.batch_size,
            moments_per_epoch=args.moments_per_epoch, device=args.device,
            threads=args.threads, num_workers=args.workers, amp=args.amp, **fields)
    except ValueError as e:
        raise CommandError(str(e)) from None


def recipe_fields(args: argparse.Namespace) -> dict:
    """Optimizer, learning rate, schedule and target scaling, with the optimizer's defaults."""
    adamw = args.optimizer == "adamw"
    return {"optimizer": args.optimizer, "lr": args.lr if args.lr is not None else
            (1e-3 if adamw else 1.0),
            "schedule": args.schedule or ("cosine" if adamw else "constant"),
            "warmup_fraction": args.warmup, "weight_decay": args.weight_decay,
            "target_scaling": args.target_scaling}


def format_losses(record: dict) -> str:
    per_mode = "  ".join(f"{m} {v:.5f}" if v is not None else f"{m} -"
                         for m, v in record["val_loss_per_mode"].items())
    val = record["val_loss"]
    return f"train {record['train_loss']:.5f}  val {val:.5f}  ({per_mode})" if val is not None \
        else f"train {record['train_loss']:.5f}  val -"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.moments import MomentError
    from multinet.runs import RunFormatError
    from multinet.train import TrainError, train
    from viewer.progress import report

    config = train_config_from(
        args, kind=args.kind, name=args.name, seed=args.seed, resume=not args.fresh,
        init_from=_fine_tune(args),
        models_dir=str(args.workspace / "models"), save_every_steps=args.save_every,
        checkpoint_dtype="float16" if args.fp16 else "float32", keep=args.keep,
        keep_state=not args.discard_state)
    bar: tqdm | None = None
    history: list[dict] = []

    def on_event(e: dict) -> None:
        nonlocal bar
        if e["type"] == "start":
            history[:] = [{k: r[k] for k in HISTORY_KEYS} for r in e.get("history", [])]
            if history:  # resumed: the epochs done before
                report(history=history, model=config.run_name)
            total = e["steps"] * e["epochs"]
            bar = tqdm(total=total, initial=e["epoch"] * e["steps"] + e["step"], unit="step",
                       desc=f"{e['name']} ({e['kind']})", dynamic_ncols=True)
            what = "resuming" if e["resumed"] else "training"
            bar.write(f"{what} {e['name']}: {e['parameters']:,} parameters, "
                      f"{e['train_moments']} training / {e['val_moments']} validation moments, "
                      f"{e['device']}" + (f" x {e['world_size']}" if e["world_size"] > 1 else ""))
        elif e["type"] == "step" and bar is not None:
            bar.update(1)
            bar.set_postfix(epoch=e["epoch"] + 1, loss=f"{e['train_loss']:.4f}")
        elif e["type"] == "epoch":
            history.append({k: e[k] for k in HISTORY_KEYS})
            report(history=history, model=config.run_name)  # a server job's result.history
            if bar is not None:
                bar.write(f"epoch {e['epoch']:3d}/{e['epochs']}  {format_losses(e)}")

    try:
        result = train(config, on_event)
    except (TrainError, MomentError, RunFormatError) as e:
        raise CommandError(str(e)) from None
    finally:
        if bar is not None:
            bar.close()
    print(summary_text(result))
    return 0


def _fine_tune(args: argparse.Namespace) -> tuple[str, ...]:
    """--fine-tune MODEL: its checkpoint files, one per network this training builds."""
    if args.fine_tune is None:
        return ()
    from multinet.dagger import DaggerError, fine_tune_sources

    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    try:
        return fine_tune_sources(args.workspace / "models", args.fine_tune, args.kind, modes)
    except DaggerError as e:
        raise CommandError(str(e)) from None


def summary_text(result) -> str:  # noqa: ANN001 - a multinet.train.TrainResult
    lines = [f"\n{result.name} ({result.kind}, {result.parameters:,} parameters)"]
    if result.history:
        best = min(result.history, key=lambda r: r["val_loss"] if r["val_loss"] is not None
                   else float("inf"))
        last = result.history[-1]
        lines.append(f"  last  epoch {last['epoch']}: {format_losses(last)}")
        lines.append(f"  best  epoch {best['epoch']}: val {best['val_loss']}")
    lines += [f"  saved {p}" for p in result.paths]
    return "\n".join(lines)
