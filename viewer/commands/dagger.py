"""`multinet-view dagger WORKSPACE --iterations K`: DAgger from simulated live corrections.

Iteration k's model drives the simulated world over the same routes, the safety driver
correcting it; the corrected drives (runs/dagger/<name>/it<k>/) are merged into the dataset
(results/dagger-<name>/dataset-it<k+1>.json) and model <name>-it<k+1> is trained on it.
Iteration 0 is --model, or a model trained on the recorded runs. Autonomy per iteration is
printed and written to results/dagger-<name>/dagger.json and .csv (beside the manifests).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path

from viewer.commands import CommandError
from viewer.names import FileName

HELP = "DAgger: drive, merge the safety driver's corrections into the data, retrain, repeat"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from viewer.commands.drive_eval import add_drive_arguments
    from viewer.commands.train import add_data_arguments

    add_data_arguments(p)  # WORKSPACE, --epochs, --modes (trained and driven), --device ...
    p.add_argument("--iterations", type=int, default=2, help="retrainings (default 2)")
    p.add_argument("--name", type=FileName, default="dagger",
                   help="session name: models <name>-it<k> (dagger)")
    p.add_argument("--model", default=None,
                   help="model to start from (iteration 0); default: train one on the runs")
    p.add_argument("--kind", choices=["multinet", "mtl", "branched"], default="multinet")
    p.add_argument("--seed", type=int, default=0, help="seed of initialisation and batches")
    add_drive_arguments(p, modes_flag=False)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.closed_loop import ClosedLoopError
    from multinet.dagger import DaggerConfig, DaggerError, run_dagger
    from multinet.moments import MomentError
    from multinet.runs import RunFormatError
    from multinet.train import TrainError
    from viewer.commands.drive_eval import DriveProgress, drive_config_from
    from viewer.commands.train import train_config_from
    from viewer.progress import report

    training = train_config_from(args, kind=args.kind, seed=args.seed, save=False)
    try:
        config = DaggerConfig(name=args.name, iterations=args.iterations,
                              drive=drive_config_from(args), training=training,
                              start_model=args.model, device=_drive_device(args.device))
    except ValueError as e:
        raise CommandError(str(e)) from None
    stages = args.iterations + 1  # iterations 0..K, each trains (except a given it0) and drives
    outer = tqdm(total=stages, desc=f"dagger {args.name}", unit="iteration", dynamic_ncols=True)
    state: dict = {"drive": None, "train": None}

    def on_event(e: dict) -> None:
        if e["type"] == "cleared":  # a killed session of this name: its leftovers went first
            outer.write(f"a killed session named {args.name!r} was cleared: {len(e['paths'])} "
                        "file(s) and folder(s) it left")
        elif e.get("stage") == "drive":
            if state["drive"] is None:
                state["drive"] = DriveProgress(f"it{e['iteration']} drives", position=1)
            state["drive"](e)
        elif e.get("stage") == "train":
            _train_progress(e, state, tqdm)
        elif e["type"] == "iteration":
            if state["drive"] is not None:
                state["drive"].close()
                state["drive"] = None
            outer.update(1)
            a = e["autonomy"]
            shown = f"{a:.1f}%" if a is not None else "-"
            outer.write(f"iteration {e['index']}: {e['model']} autonomy {shown}, "
                        f"{e['runs']} runs (+{e['added_moments']} correction moments)")
            report(message=f"iteration {e['index']} autonomy {a}",
                   **{f"autonomy_it{e['index']}": a})

    try:
        iterations = run_dagger(args.workspace, config, on_event)
    except (DaggerError, ClosedLoopError, TrainError, MomentError, RunFormatError) as e:
        raise CommandError(str(e)) from None
    finally:
        for bar in (state["drive"], state["train"]):
            if bar is not None:
                bar.close()
        outer.close()
    _write(args.workspace, args.name, config, iterations)
    print(table(iterations))
    return 0


def _drive_device(device: str) -> str:
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def _train_progress(e: dict, state: dict, tqdm) -> None:  # noqa: ANN001 - the tqdm class
    if e["type"] == "start":
        state["train"] = tqdm(total=e["steps"] * e["epochs"], desc=f"train {e['name']}",
                              unit="step", position=1, leave=False, dynamic_ncols=True)
    elif e["type"] == "step" and state["train"] is not None:
        state["train"].update(1)
    elif e["type"] == "done" and state["train"] is not None:
        state["train"].close()
        state["train"] = None


def _write(workspace: Path, name: str, config, iterations: list) -> None:  # noqa: ANN001
    from dataclasses import asdict

    from multinet.checkpoints import write_atomic
    from viewer.commands.drive_eval import _json_safe
    from viewer.progress import report

    doc = _json_safe({"name": name, "drive": config.drive.to_dict(),
                      "training": config.training.to_dict(),
                      "iterations": [asdict(it) for it in iterations]})
    folder = workspace / "results" / f"dagger-{name}"  # beside its dataset manifests: listed
    write_atomic(folder / "dagger.json", json.dumps(doc, indent=1).encode())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["iteration", "model", "dataset", "runs", "added_runs", "added_moments",
                "autonomy_pooled", *[f"autonomy_{r['mode']}" for r in iterations[0].summary]])
    for it in iterations:
        w.writerow([it.index, it.model, it.dataset, it.runs, len(it.added_runs),
                    it.added_moments, it.autonomy, *[r["mean"] for r in it.summary]])
    write_atomic(folder / "dagger.csv", buf.getvalue().encode())
    print(f"written to {folder / 'dagger.json'} and .csv")
    report(1.0, "done", results=f"results/dagger-{name}/dagger.json",
           models=[it.model for it in iterations])


def table(iterations: list) -> str:
    modes = [r["mode"] for r in iterations[0].summary]
    lines = [f"{'it':>3s} {'model':20s} {'runs':>5s} {'+moments':>9s} {'autonomy %':>11s}"
             + "".join(f"{m:>10s}" for m in modes) + f"{'metres':>8s} {'finished':>8s}"]
    for it in iterations:
        a = f"{it.autonomy:11.1f}" if it.autonomy is not None else f"{'-':>11s}"
        per = "".join(f"{r['mean']:10.1f}" if r["n"] else f"{'-':>10s}" for r in it.summary)
        metres = sum(r["distance_m"] for r in it.summary) / max(len(it.summary), 1)
        drives = sum(len(r["autonomy"]) for r in it.summary)
        done = f"{sum(r['finished'] for r in it.summary)}/{drives}"
        lines.append(f"{it.index:3d} {it.model:20s} {it.runs:5d} {it.added_moments:9d} {a}{per}"
                     f"{metres:8.1f} {done:>8s}")
    return "\n".join(lines)
