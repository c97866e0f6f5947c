"""`multinet-view evaluate WORKSPACE --models NAME...`: validation loss per mode of saved models.

Each model is scored on the validation split it was trained with (the paper's loss: MSE of the
10th steer and 10th motor), on every run or the `--runs` named; the table is printed and
written to WORKSPACE/results/evaluation/ as evaluation.json and evaluation.csv (a folder, as
GET /api/v1/results lists).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path

from viewer.commands import CommandError

HELP = "validation loss per behavioral mode of saved models, as a table and in results/"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("workspace", type=Path, metavar="WORKSPACE", help="folder with runs/, models/")
    p.add_argument("--models", nargs="*", default=None, metavar="NAME",
                   help="model names as listed in models/ (default: all)")
    p.add_argument("--runs", nargs="+", default=None, metavar="NAME",
                   help="score these runs only (names as in the API; default: every run), e.g. "
                        "the one run the Compare tab shows")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--batch-size", type=int, default=256, help="moments per batch (256)")
    from viewer.commands.drive_eval import add_drive_arguments  # closed loop (issue 8)

    add_drive_arguments(p, evaluate=True)


def run(args: argparse.Namespace) -> int:
    if getattr(args, "drive", False):  # closed loop: autonomy % (viewer/commands/drive_eval.py)
        from viewer.commands.drive_eval import run_drive

        return run_drive(args)
    if getattr(args, "ray", None) is not None:
        raise CommandError("--ray runs the closed loop's drives: give it with --drive")
    from multinet.checkpoints import CheckpointError, write_atomic
    from multinet.evaluate import evaluate_model
    from multinet.moments import MomentError
    from viewer.commands.model_choice import pick_models
    from viewer.commands.train import workspace_runs

    runs = workspace_runs(args.workspace, getattr(args, "runs", None))
    chosen = pick_models(args.workspace, args.models)
    results = []
    for name in chosen:
        try:
            results.append(evaluate_model(chosen[name], runs, batch_size=args.batch_size,
                                          device=args.device))
        except (CheckpointError, MomentError, ValueError) as e:
            raise CommandError(f"{name}: {e}") from None
    print(table(results))
    out = args.workspace / "results" / "evaluation"  # results/ lists folders
    write_atomic(out / "evaluation.json", json.dumps(results, indent=1).encode())
    write_atomic(out / "evaluation.csv", to_csv(results).encode())
    if len({r["split_fingerprint"] for r in results}) > 1:
        print("note: the models were trained on different splits; their losses are not on the "
              "same validation moments")
    print(f"written to {out / 'evaluation.json'} and {out / 'evaluation.csv'}")
    return 0


def _modes(results: list[dict]) -> list[str]:
    return list(dict.fromkeys(m for r in results for m in r["val_loss_per_mode"]))


def table(results: list[dict]) -> str:
    modes = _modes(results)
    cell = lambda v: f"{v:10.5f}" if v is not None else f"{'-':>10s}"  # noqa: E731
    head = f"{'model':24s} {'kind':9s} {'epoch':>5s} " + " ".join(f"{m:>10s}" for m in modes)
    lines = [head + f" {'overall':>10s}"]
    for r in results:
        lines.append(f"{r['name']:24s} {r['kind']:9s} {r['epoch'] or '-':>5} "
                     + " ".join(cell(r["val_loss_per_mode"].get(m)) for m in modes)
                     + f" {cell(r['val_loss'])}")
    lines.append("")
    lines.append("each mode's loss / that mode's constant (its training-split mean; below 1 is "
                 "learning, issue 23 aims at 0.5):")
    ratio = lambda v: f"{v:10.3f}" if v is not None else f"{'-':>10s}"  # noqa: E731
    for r in results:
        lines.append(f"{r['name']:24s} {r['kind']:9s} {'':>5s} "
                     + " ".join(ratio(r.get("ratio_per_mode", {}).get(m)) for m in modes))
    return "\n".join(lines)


def to_csv(results: list[dict]) -> str:
    modes = _modes(results)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["model", "kind", "epoch", "split_fingerprint", *modes, "overall",
                *[f"{m}_ratio" for m in modes]])  # loss / the mode's constant
    for r in results:
        w.writerow([r["name"], r["kind"], r["epoch"], r["split_fingerprint"],
                    *[r["val_loss_per_mode"].get(m) for m in modes], r["val_loss"],
                    *[r.get("ratio_per_mode", {}).get(m) for m in modes]])
    return buf.getvalue()
