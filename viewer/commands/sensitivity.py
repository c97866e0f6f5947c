"""`multinet-view sensitivity WORKSPACE --model M`: how much the behavioral mode changes a model.

For every run (or the `--runs` named), the model predicts each moment under every mode it knows
(`multinet.counterfactual`: a MultiNet's one-hot, a branched net's heads, an MTL group's
networks) and measures how far apart the modes take the car at the 10th step, in metres. The
table has one row per run and one for all runs together: the median metres per mode pair and of
the largest pair, the fraction of moments where the mode changes nothing (no two modes
`NO_DIFFERENCE_M` apart) and where each pair's two modes do not differ, and whether the model
ignores the mode altogether. It is printed and written as CSV (atomically) to `--out`, by
default WORKSPACE/results/sensitivity/MODEL.csv.
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

from viewer.commands import CommandError
from viewer.names import FileName

HELP = "how far apart a model's behavioral modes take the car (metres at step 10), per run"
ALL = "all"  # the row of every run pooled


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("workspace", type=Path, metavar="WORKSPACE", help="folder with runs/, models/")
    p.add_argument("--model", type=FileName, required=True, metavar="NAME",
                   help="a model name as in models/")
    p.add_argument("--runs", nargs="+", default=None, metavar="NAME",
                   help="these runs only (names as in the API; default: every run)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.csv",
                   help="where the table goes (default WORKSPACE/results/sensitivity/NAME.csv)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--batch-size", type=int, default=64, help="moments per batch (64)")
    from viewer.cluster import add_ray_argument

    add_ray_argument(p)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.checkpoints import CheckpointError, load_predictor
    from multinet.counterfactual import (
        predict_run_modes,
        run_sensitivity,
        summary,
    )
    from multinet.runs import Run, RunFormatError
    from multinet.trajectory import ParamsError, run_geometry
    from viewer.cluster import absolute_workspace
    from viewer.commands.model_choice import pick_models
    from viewer.commands.train import workspace_runs

    absolute_workspace(args)  # only with --ray
    if args.batch_size < 1:
        raise CommandError(f"--batch-size must be at least 1, got {args.batch_size}")
    out = args.out or args.workspace / "results" / "sensitivity" / f"{args.model}.csv"
    if out.suffix != ".csv":
        raise CommandError(f"--out must be a .csv file, not {out}")
    runs = workspace_runs(args.workspace, args.runs)
    info = pick_models(args.workspace, [args.model])[args.model]
    try:
        predictor = load_predictor(info, args.device)
        stride = _stride(info)
        sizes = {}
        for path in runs:
            with Run(path) as r:
                sizes[path] = (len(r), run_geometry(r, stride))
    except (CheckpointError, RunFormatError, ParamsError, ValueError, RuntimeError) as e:
        raise CommandError(f"{args.model}: {e}") from None
    if getattr(args, "ray", None) is not None:
        parts = _on_cluster(args, info, list(sizes), stride)
        rows = [{"run": _run_name(args.workspace, path), **summary(sens)}
                for path, sens in zip(sizes, parts, strict=True)]
        return _finish(args, out, rows, parts)
    rows, parts = [], []
    bar = tqdm(total=sum(n for n, _ in sizes.values()), desc=f"sensitivity {args.model}",
               unit="frame", dynamic_ncols=True)
    with bar:
        for path, (n, geo) in sizes.items():
            done = bar.n
            try:
                values = predict_run_modes(
                    predictor, path, n, len(info.modes), args.batch_size,
                    progress=lambda f, done=done, n=n: bar.update(done + round(f * n) - bar.n))
            except (RunFormatError, ValueError, RuntimeError) as e:
                raise CommandError(f"{args.model} on {path.name}: {e}") from None
            sens = run_sensitivity(values, info.modes, geo)
            parts.append(sens)
            rows.append({"run": _run_name(args.workspace, path), **summary(sens)})
    return _finish(args, out, rows, parts)


def _on_cluster(args: argparse.Namespace, info, paths: list[Path], stride: int) -> list:  # noqa: ANN001
    """Each run's sensitivity as a Ray task (the model loaded by the worker), in run order."""
    from multinet.counterfactual import model_run_sensitivity
    from multinet.runs import RunFormatError
    from viewer.cluster import maybe_cluster

    units = [(info, p, info.modes, stride, args.batch_size, args.device) for p in paths]
    with maybe_cluster(args) as cluster:
        try:
            done = dict(cluster.map(model_run_sensitivity, units, gpu=args.device != "cpu",
                                    desc=f"sensitivity {args.model}"))
        except (RunFormatError, ValueError, RuntimeError) as e:
            raise CommandError(f"{args.model}: {str(e).splitlines()[0]}") from None
    return [done[i] for i in range(len(paths))]


def _finish(args: argparse.Namespace, out: Path, rows: list[dict], parts: list) -> int:
    """The pooled row, the table printed, the CSV written (atomically)."""
    from multinet.counterfactual import NO_DIFFERENCE_M, model_summary

    rows.append({"run": ALL, **model_summary(parts)})
    print(table(rows))
    from multinet.checkpoints import write_atomic

    write_atomic(out, to_csv(rows).encode())
    print(f"the mode changes nothing where the modes end under {NO_DIFFERENCE_M} m apart; "
          f"written to {out}")
    if rows[-1]["ignores_mode"]:
        print(f"{args.model} ignores the mode: every mode gives the same path at every moment")
    return 0


def _stride(info) -> int:  # noqa: ANN001 - a ModelInfo
    from multinet.predict import moment_config

    return moment_config(info.meta).stride


def _run_name(workspace: Path, path: Path) -> str:
    """The run's name as the API and `--runs` have it (`sub--stem` in a subfolder)."""
    from viewer.workspace import SUBFOLDER_JOIN

    folder = workspace / "runs" if (workspace / "runs").is_dir() else workspace
    return SUBFOLDER_JOIN.join(path.relative_to(folder).with_suffix("").parts)


def columns(rows: list[dict]) -> list[str]:
    pairs = list(rows[0]["median_m"])
    return ["run", "moments", *(f"median_m_{p}" for p in pairs), "median_max_m",
            "changes_nothing", *(f"changes_nothing_{p}" for p in pairs), "ignores_mode",
            "threshold_m"]


def _flat(row: dict) -> dict:
    flat = {k: v for k, v in row.items()
            if k not in ("median_m", "changes_nothing_pair", "modes")}
    flat.update({f"median_m_{p}": v for p, v in row["median_m"].items()})
    flat.update({f"changes_nothing_{p}": v for p, v in row["changes_nothing_pair"].items()})
    return flat


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns(rows), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow(_flat(row))
    return buf.getvalue()


def table(rows: list[dict]) -> str:
    names = columns(rows)
    cell = lambda v: "-" if v is None else f"{v:.4f}" if isinstance(v, float) else str(v)  # noqa: E731
    width = max(len(r["run"]) for r in rows)
    shown = names[1:-1]  # run first; threshold_m is said below the table
    lines = [f"{'run':{width}s} " + " ".join(shown)]
    for row in rows:
        flat = _flat(row)
        lines.append(f"{row['run']:{width}s} "
                     + " ".join(f"{cell(flat[c]):>{len(c)}s}" for c in shown))
    return "\n".join(lines)
