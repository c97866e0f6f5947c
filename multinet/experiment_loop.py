"""The experiment's closed-loop half: every trial's model drives a benchmark route set.

After the trials of `multinet.experiment` each model (kind x trial) drives every mode over the
same routes (`multinet.route_sets`), the safety driver correcting it; the paper's Table 3 is
autonomy % per kind and mode, the mean over trials of each model's mean over routes, with a
95% t interval over trials. Beside it, per mode, the correlation of offline validation loss
with autonomy over all trained models: does the number we can compute without a car predict
the one we cannot? Every figure keeps the drives (run files) behind it, so the page links to
them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy import stats

from multinet.evaluate import mean_ci

OVERALL = "overall"


def correlation(x: list[float], y: list[float], confidence: float = 0.95) -> dict:
    """Pearson r of x and y with a Fisher-z interval, and n; r None below 3 points or when
    either side does not vary (a correlation is undefined there)."""
    pairs = [(a, b) for a, b in zip(x, y, strict=True)
             if a is not None and b is not None and math.isfinite(a) and math.isfinite(b)]
    n = len(pairs)
    out: dict = {"n": n, "r": None, "low": None, "high": None, "p": None}
    if n < 3:
        return out
    a, b = np.array(pairs).T
    if a.std() == 0 or b.std() == 0:
        return out
    r, p = stats.pearsonr(a, b)
    out.update(r=float(r), p=float(p))
    if n > 3 and abs(r) < 1:
        z, half = math.atanh(r), stats.norm.ppf((1 + confidence) / 2) / math.sqrt(n - 3)
        out.update(low=math.tanh(z - half), high=math.tanh(z + half))
    return out


def _checkpoint_training(info: object) -> dict:
    """Optimizer and target scaling, where the checkpoint's metadata carries them."""
    meta = getattr(info, "meta", {}) or {}
    return {k: meta[k] for k in ("optimizer", "target_scaling") if k in meta}


def closed_loop(config: object, results: dict, emit: Callable[[dict], None],
                name_run: Callable[[Path], str] | None = None,
                map_units: Callable | None = None) -> dict:
    """Drive every trial's model (and the references) on config.route_set; Table 3, r per mode.

    Returns the summary's closed-loop keys: "route_set", "autonomy" (per kind and mode: mean
    and CI over trials), "models" (per model: its drives' autonomy and mean per mode, its final
    validation loss per mode), "references", "correlation" (per mode), "training".
    """
    from multinet.checkpoints import list_models
    from multinet.closed_loop import (
        DriveConfig,
        Driver,
        drive_models,
        model_policy,
        plan_routes,
        reference_drivers,
        summarize,
    )

    modes = tuple(config.train.mode_names)
    drive = DriveConfig(modes=modes, route_set=config.route_set, seed=config.base_seed)
    infos = {i.name: i for i in list_models(config.models_dir) if i.error is None}
    names = [f"{k}-trial{t}" for t in range(config.trials) for k in config.kinds]
    missing = [n for n in names if n not in infos]
    if missing:
        raise ValueError(f"the experiment's model {missing[0]} is missing from "
                         f"{config.models_dir}; run the experiment again")
    here = map_units is None  # elsewhere, each worker loads its model from the shared path
    drivers = [*reference_drivers(config.references),
               *[Driver(n, infos[n].kind, infos[n].modes,
                        model_policy(infos[n]) if here else None, infos[n]) for n in names]]

    def progress(e: dict) -> None:
        emit({"type": "drive", "done": e["done"], "total": e["total"],
              "result": e["result"]})

    drives = drive_models(drivers, drive, Path(config.drives_dir), progress, map_units)
    rows = summarize(drives, drive.confidence)
    root = Path(config.drives_dir)
    per_model: dict[str, dict] = {}
    for r in drives:
        m = per_model.setdefault(r.model, {"kind": r.kind, "drives": {}})
        m["drives"].setdefault(r.mode, []).append(
            {"route": r.route, "autonomy": r.autonomy,
             "run": name_run(Path(r.path)) if name_run else Path(r.path).stem,
             "world": r.world, "takeovers": r.takeovers})
    for row in rows:
        per_model[row["model"]].setdefault("autonomy", {})[row["mode"]] = [
            row["mean"], row["low"], row["high"]]
    trial_of = {f"{k}-trial{t}": (t, k) for t in range(config.trials) for k in config.kinds}
    for name, (t, k) in trial_of.items():
        curves = results[(t, k)]["curves"]
        per_model[name]["trial"] = t
        per_model[name]["val_loss"] = {m: curves[m][-1] for m in (*modes, OVERALL)}
    autonomy = {k: {m: mean_ci([per_model[n]["autonomy"].get(m, [None])[0]
                                for n, (_, kk) in trial_of.items() if kk == k])
                    for m in modes} for k in config.kinds}
    corr = {m: correlation([per_model[n]["val_loss"][m] for n in trial_of],
                           [per_model[n]["autonomy"].get(m, [None])[0] for n in trial_of])
            for m in modes}
    plan = plan_routes(drive)
    return {
        "route_set": {**plan.describe(), "drives": root.name},
        "autonomy": autonomy,
        "models": per_model,
        "references": [r for r in config.references],
        "correlation": corr,
        "training": {n: _checkpoint_training(infos[n]) for n in names},
    }


def autonomy_rows(summary: dict) -> list[list]:
    """Table 3 as CSV rows: kind, mode, mean, CI, trials; then the reference drivers."""
    rows: list[list] = [["driver", "mode", "autonomy_mean", "ci95_low", "ci95_high", "n"]]
    for kind, per_mode in summary.get("autonomy", {}).items():
        n = sum(1 for m in summary["models"].values() if m["kind"] == kind)
        rows += [[kind, m, *v, n] for m, v in per_mode.items()]
    for name in summary.get("references", []):
        for m, v in summary["models"][name].get("autonomy", {}).items():
            rows.append([name, m, *v, len(summary["models"][name]["drives"][m])])
    return rows


def correlation_rows(summary: dict) -> list[list]:
    rows: list[list] = [["mode", "r", "ci95_low", "ci95_high", "p", "models"]]
    for m, c in summary.get("correlation", {}).items():
        rows.append([m, c["r"], c["low"], c["high"], c["p"], c["n"]])
    return rows


def plot_scatter(summary: dict, colors: dict, labels: dict) -> bytes:
    """Validation loss (x) against autonomy % (y) per mode, one point per trained model."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes = list(summary["correlation"])
    fig, axes = plt.subplots(1, len(modes), figsize=(4 * len(modes), 3.6), dpi=100,
                             squeeze=False)
    for ax, mode in zip(axes[0], modes, strict=True):
        for kind in summary["autonomy"]:
            pts = [(m["val_loss"][mode], m["autonomy"].get(mode, [math.nan])[0])
                   for m in summary["models"].values() if m["kind"] == kind]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.scatter(x, y, color=colors.get(kind), label=labels.get(kind, kind))
        c = summary["correlation"][mode]
        r = "r undefined" if c["r"] is None else f"r = {c['r']:+.2f}"
        ax.set(title=f"{mode} ({r}, n = {c['n']})", xlabel="validation loss",
               ylabel="autonomy %")
        ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def plot_table(title: str, header: list[str], rows: list[list[str]]) -> bytes:
    """A table as a PNG (the paper's Table 2 and Table 3 layouts), for a report or a slide."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1.9 * len(header), 0.45 * (len(rows) + 2)), dpi=100)
    ax.axis("off")
    table = ax.table(cellText=rows, colLabels=header, loc="center", cellLoc="center")
    table.scale(1, 1.3)
    ax.set_title(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def dumps(x: object) -> bytes:
    return json.dumps(x, indent=1).encode()
