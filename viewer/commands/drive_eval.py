"""`multinet-view evaluate WORKSPACE --drive`: models drive the simulated world, autonomy %.

Not a command of its own: `evaluate --drive` dispatches here, and `dagger` shares the drive
flags. Each model drives each mode over the same routes (the safety driver correcting); drives
are written under WORKSPACE/runs/drives/<name>/ (the viewer replays them, correction segments
included), results to WORKSPACE/results/<name>/autonomy.json and .csv (a folder, as
GET /api/v1/results lists and the Evaluate tab shows), and the paper's Table 3 layout
(autonomy % per model and mode, mean and 95% CI over routes) is printed with the validation
loss and ΔLoss% beside it.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import time
from pathlib import Path

from viewer.commands import CommandError
from viewer.names import FileName

RESULT_JSON, RESULT_CSV = "autonomy.json", "autonomy.csv"  # in results/<name>/


def add_drive_arguments(p: argparse.ArgumentParser, *, evaluate: bool = False,
                        modes_flag: bool = True) -> None:
    """The flags that say which routes are driven and how (DriveConfig fields).

    evaluate: also --drive (switch evaluate to closed loop), --name and --force.
    """
    g = p.add_argument_group("closed-loop drives (evaluate --drive)" if evaluate else
                             "closed-loop drives")
    if evaluate:
        g.add_argument("--drive", action="store_true",
                       help="drive the simulated world: autonomy %% per model and mode")
        g.add_argument("--name", type=FileName, default=None,
                       help="name of the drive evaluation (default drive-DATE-TIME)")
        g.add_argument("--force", action="store_true", help="replace drives of the same name")
    if modes_flag:
        g.add_argument("--modes", default="direct,follow,furtive",
                       help="behavioral modes to drive, comma-separated (default all three)")
    g.add_argument("--routes", type=int, default=5,
                   help="routes per model and mode: start points around the world (5)")
    g.add_argument("--distance", type=float, default=100.0, metavar="M",
                   help="metres each route drives (100); 0: drive --seconds instead")
    g.add_argument("--seconds", type=float, default=120.0,
                   help="longest time a drive may take, or its time with --distance 0 (120)")
    g.add_argument("--world-seed", type=int, default=0, help="the world driven (0: sample's)")
    g.add_argument("--condition", default="day", help="lighting-ground, e.g. day, night-wet")
    g.add_argument("--drive-seed", type=int, default=0, help="seed of the routes' drives (0)")
    g.add_argument("--route-set", default=None, metavar="NAME",
                   help="a benchmark route set (bench: 8 routes x 60 s per mode; short: 4 x 15 s;"
                        " smoke: 2 x 5 s), replacing --routes, --distance, --seconds, "
                        "--world-seed and --condition")
    if evaluate:
        from viewer.cluster import add_ray_argument

        add_ray_argument(g)
        g.add_argument("--references", default="", metavar="NAMES",
                       help="reference drivers beside the models, comma-separated: constant "
                            "(straight ahead, a policy that learnt nothing), expert (the mode's "
                            "own expert); with --models given no names, only these drive")


def drive_config_from(args: argparse.Namespace):  # noqa: ANN201 - a DriveConfig
    from multinet.closed_loop import DriveConfig
    from multinet.sim import Condition, WorldError

    try:
        Condition.parse(args.condition)
        return DriveConfig(
            modes=tuple(m.strip() for m in args.modes.split(",") if m.strip()),
            routes=args.routes, distance_m=args.distance or None, seconds=args.seconds,
            world_seed=args.world_seed, condition=args.condition, seed=args.drive_seed,
            route_set=getattr(args, "route_set", None))
    except (ValueError, WorldError) as e:
        raise CommandError(str(e)) from None


class DriveProgress:
    """A tqdm bar over drives (the server's job worker turns it into job progress)."""

    def __init__(self, desc: str, position: int | None = None) -> None:
        self.desc, self.position, self.bar = desc, position, None
        self.sim_s = self.wall_s = 0.0

    def __call__(self, event: dict) -> None:
        from tqdm import tqdm

        if event["type"] != "drive":
            return
        if self.bar is None:
            self.bar = tqdm(total=event["total"], desc=self.desc, unit="drive",
                            dynamic_ncols=True, position=self.position, leave=True)
        r = event["result"]
        if r is None:  # the start: the bar is drawn before the first drive
            return
        self.sim_s += r["sim_s"]
        self.wall_s += r["wall_s"]
        self.bar.update(1)
        a = r["autonomy"]
        self.bar.set_postfix(last=f"{r['model']}/{r['mode']}/{r['route']} "
                             + (f"{a:.1f}%" if a is not None else "-"),
                             speed=f"{self.sim_s / max(self.wall_s, 1e-9):.1f}x")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _cell(row: dict | None) -> str:
    if row is None or row["n"] == 0 or math.isnan(row["mean"]):
        return f"{'-':>20s}"
    if math.isnan(row["low"]):
        return f"{row['mean']:6.1f} (n={row['n']})".rjust(20)
    return f"{row['mean']:6.1f} ± {row['mean'] - row['low']:4.1f} (n={row['n']})".rjust(20)


def autonomy_table(summary: list[dict], validation: list[dict], delta: dict) -> str:
    """Rows: models; columns: modes (autonomy %, mean ± 95% CI half-width), then val loss."""
    modes = list(dict.fromkeys(r["mode"] for r in summary))
    models = list(dict.fromkeys((r["model"], r["kind"]) for r in summary))
    cells = {(r["model"], r["mode"]): r for r in summary}
    val = {v["name"]: v for v in validation}
    head = f"{'autonomy %':22s} {'kind':9s}" + "".join(f"{m:>21s}" for m in modes)
    head += f" {'val loss':>10s}" if validation else ""
    lines = [head]
    for name, kind in models:
        line = f"{name:22s} {kind:9s}" + "".join(f" {_cell(cells.get((name, m)))}" for m in modes)
        v = val.get(name, {}).get("val_loss")
        line += f" {v:10.5f}" if v is not None else (f" {'-':>10s}" if validation else "")
        lines.append(line)
    for name, _ in models:
        rows = [cells[(name, m)] for m in modes if (name, m) in cells]
        unfinished = sum(len(r["autonomy"]) - r["finished"] for r in rows)
        if unfinished > 0:
            lines.append(f"note: {name} did not finish {unfinished} route(s) in time (a car "
                         "that stands still is never corrected)")
    if delta:
        lines.append("validation ΔLoss% (MTL - MultiNet) / MultiNet: " + "  ".join(
            f"{m} {d:+.1f}" if d is not None else f"{m} -" for m, d in delta.items()))
    return "\n".join(lines)


def to_csv(summary: list[dict], validation: list[dict]) -> str:
    val = {v["name"]: v for v in validation}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["model", "kind", "mode", "routes", "autonomy_mean", "ci_low", "ci_high",
                "autonomy_pooled", "corrections", "mean_distance_m", "finished", "val_loss_mode"])
    for r in summary:
        per_mode = val.get(r["model"], {}).get("val_loss_per_mode", {})
        w.writerow([r["model"], r["kind"], r["mode"], r["n"], r["mean"], r["low"], r["high"],
                    r["pooled"], r["corrections"], r["distance_m"], r["finished"],
                    per_mode.get(r["mode"])])
    return buf.getvalue()


def _json_safe(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def validation_of(infos: list, runs: list[Path], batch_size: int, device: str) -> list[dict]:
    """Offline validation loss of each model on the recorded runs (skipped when there are none)."""
    from multinet.evaluate import evaluate_model

    if not runs:
        return []
    out = []
    for info in infos:
        try:
            out.append(evaluate_model(info, runs, batch_size=batch_size, device=device))
        except ValueError as e:  # a model whose modes the runs lack: no loss, the drives go on
            print(f"note: no validation loss for {info.name}: {e}")
    return out


def run_name(workspace: Path, path: Path) -> str:
    """The name the viewer lists a drive's run by (`viewer.workspace.Workspace.run_index`)."""
    from viewer.workspace import SUBFOLDER_JOIN

    return SUBFOLDER_JOIN.join(path.relative_to(workspace / "runs").with_suffix("").parts)


def run_drive(args: argparse.Namespace) -> int:
    """`evaluate --drive`: drive, summarize, write, print."""
    from multinet.checkpoints import CheckpointError, write_atomic
    from multinet.closed_loop import (
        ClosedLoopError,
        Driver,
        data_runs,
        delta_loss,
        drive_models,
        model_policy,
        plan_routes,
        realtime_factor,
        reference_drivers,
        summarize,
    )
    from viewer.cluster import absolute_workspace
    from viewer.commands.model_choice import pick_models
    from viewer.progress import report

    absolute_workspace(args)  # only with --ray
    config = drive_config_from(args)
    references = [n.strip() for n in getattr(args, "references", "").split(",") if n.strip()]
    only_references = references and args.models is not None and not args.models
    chosen = {} if only_references else pick_models(args.workspace, args.models)
    name = args.name or time.strftime("drive-%Y%m%d-%H%M%S")
    out_dir = args.workspace / "runs" / "drives" / name
    if out_dir.exists() and any(out_dir.iterdir()) and not args.force:
        raise CommandError(f"{out_dir} holds drives already; pass --force or another --name")
    infos = list(chosen.values())
    progress = DriveProgress("drives")
    from viewer.cluster import maybe_cluster

    here = getattr(args, "ray", None) is None  # elsewhere each worker loads its own model
    try:
        drivers = [*reference_drivers(references),
                   *[Driver(i.name, i.kind, i.modes, model_policy(i, args.device) if here
                            else None, i) for i in infos]]
        with maybe_cluster(args) as cluster:
            results = drive_models(drivers, config, out_dir, progress,
                                   None if cluster is None else cluster.map, args.device)
        validation = validation_of(infos, data_runs(args.workspace), args.batch_size,
                                   args.device)
    except (CheckpointError, ClosedLoopError, ValueError) as e:
        raise CommandError(str(e)) from None
    finally:
        progress.close()
    summary = summarize(results, config.confidence)
    delta = delta_loss(validation)
    factor = realtime_factor(results)
    doc = _json_safe({
        "name": name, "config": config.to_dict(), "routes": plan_routes(config).describe(),
        "summary": summary, "validation": validation,
        "delta_loss_percent": delta, "realtime_factor": factor,
        "drives": [{**r.__dict__, "path": str(Path(r.path).relative_to(args.workspace)),
                    "run": run_name(args.workspace, Path(r.path))} for r in results]})
    folder = args.workspace / "results" / name  # a folder: GET /api/v1/results lists it
    write_atomic(folder / RESULT_JSON, json.dumps(doc, indent=1).encode())
    write_atomic(folder / RESULT_CSV, to_csv(summary, validation).encode())
    print(autonomy_table(summary, validation, delta))
    print(f"{len(results)} drives, {sum(r.sim_s for r in results):.0f} simulated s at "
          f"{factor:.1f}x real time; runs in {out_dir}")
    print(f"written to {folder / RESULT_JSON} and {folder / RESULT_CSV}")
    report(1.0, "done", results=f"results/{name}/{RESULT_JSON}", drives=f"runs/drives/{name}",
           realtime_factor=factor)
    return 0
