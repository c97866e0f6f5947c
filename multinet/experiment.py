"""The paper's experiment: MultiNet against one MTL network per mode, over seeded trials.

Each trial trains every kind with the same seed and the same number of moments per epoch
(MultiNet and each MTL network alike), and records the validation loss per mode and overall
after every epoch. The summary gives, per kind, mode and epoch, the mean and 95% t-interval over
trials; ΔLoss% = (MTL - MultiNet) / MultiNet x 100 per mode (from the means, and paired per
trial with its own interval); whether the intervals overlap; and the parameter counts.

Files (in `out_dir`, usually WORKSPACE/results/<name>/): experiment.json (everything),
curves.csv, trials.csv, delta.csv, and plots loss_overall.png, loss_<mode>.png. Each finished
(trial, kind) is kept in trials/, so an interrupted experiment re-run with the same settings
goes on where it stopped.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from multinet.checkpoints import write_atomic
from multinet.evaluate import curve_ci, delta_loss_percent, intervals_overlap, mean_ci
from multinet.nets import parameter_counts
from multinet.train import TrainConfig, check_validation, train

OVERALL = "overall"


@dataclass(frozen=True)
class ExperimentConfig:
    """Trials of each kind on the same data; `train` holds the shared training settings."""

    out_dir: str
    train: TrainConfig = field(default_factory=lambda: TrainConfig(save=False))
    trials: int = 8
    kinds: tuple[str, ...] = ("multinet", "mtl")
    base_seed: int = 0  # trial t uses seed base_seed + t, the same for every kind
    jobs: int = 1  # trials in parallel processes (each gets cores // jobs threads)
    route_set: str | None = None  # closed loop: every trial's model drives this route set
    drives_dir: str | None = None  # where the drives go as runs (WORKSPACE/runs/drives/NAME)
    references: tuple[str, ...] = ()  # reference drivers on the same routes (constant, expert)

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        if self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")
        if self.train.moments.val_fraction == 0:
            raise ValueError("an experiment compares validation losses: --val-fraction must be > 0")
        if "multinet" not in self.kinds or len(self.kinds) < 2:
            raise ValueError(
                f"kinds {self.kinds} must hold multinet and a baseline (mtl, branched)")
        object.__setattr__(self, "kinds", tuple(self.kinds))
        object.__setattr__(self, "references", tuple(self.references))
        object.__setattr__(self, "train", replace(self.train, save=False, models_dir=None))
        if self.route_set is not None:
            from multinet.route_sets import route_set

            route_set(self.route_set)  # RouteSetError (a ValueError) naming the sets
            if self.drives_dir is None:
                raise ValueError("a closed-loop experiment needs drives_dir (where drives go)")

    @property
    def models_dir(self) -> Path:
        """Where the trials' final models go when they are to drive (results/NAME/models)."""
        return Path(self.out_dir) / "models"

    def trial_config(self, trial: int, kind: str) -> TrainConfig:
        config = replace(self.train, kind=kind, seed=self.base_seed + trial,  # type: ignore
                         name=f"{kind}-trial{trial}")
        if self.route_set is None:
            return config
        return replace(config, save=True, models_dir=str(self.models_dir), keep_state=False)

    def key(self) -> str:
        d = self.train.to_dict()
        for k in ("device", "threads", "num_workers", "val_batch_size"):
            d.pop(k, None)
        return json.dumps(d, sort_keys=True)


def _curves(history: list[dict], modes: tuple[str, ...]) -> dict[str, list[float | None]]:
    out = {m: [r["val_loss_per_mode"].get(m) for r in history] for m in modes}
    out[OVERALL] = [r["val_loss"] for r in history]
    return out


def run_trial(config_dict: dict, threads: int | None = None) -> dict:
    """One (trial, kind) training with no checkpoints; returns its per-epoch curves."""
    config = TrainConfig.from_dict(config_dict)
    if threads:
        config = replace(config, threads=threads)
    result = train(config)
    return {"kind": config.kind, "seed": config.seed, "parameters": result.parameters,
            "curves": _curves(result.history, config.mode_names),
            "train_loss": [r["train_loss"] for r in result.history],
            "seconds": sum(r["seconds"] for r in result.history),
            "provenance": result.provenance}


def _trial_path(config: ExperimentConfig, trial: int, kind: str) -> Path:
    return Path(config.out_dir) / "trials" / f"trial{trial:02d}-{kind}.json"


def _load_done(config: ExperimentConfig, trial: int, kind: str) -> dict | None:
    path = _trial_path(config, trial, kind)
    if not path.exists():
        return None
    done = json.loads(path.read_text())
    stem = f"{kind}-trial{trial}"
    model = [config.models_dir / f"{stem}.safetensors", *config.models_dir.glob(f"{stem}-*")]
    if config.route_set is not None and not any(p.exists() for p in model):
        return None  # it is to drive, and its model is gone: train it again
    return done["result"] if done.get("key") == config.key() else None


def run_experiment(config: ExperimentConfig,
                   on_event: Callable[[dict], None] | None = None,
                   name_run: Callable[[Path], str] | None = None,
                   map_units: Callable[..., Iterable[tuple[int, Any]]] | None = None) -> dict:
    """Run (or finish) every trial, then write and return the summary.

    name_run: a drive's run file -> the name the viewer opens it by (kept with each drive).
    map_units: run the (trial, kind) trainings and the drives elsewhere (viewer/cluster.py:
    Ray tasks), yielding (index, result) as each finishes; this process still writes every
    file. None: here, in order (or in `jobs` processes).
    """
    emit = on_event or (lambda e: None)
    check_validation(config.train)
    jobs = [(t, k) for t in range(config.trials) for k in config.kinds]
    results: dict[tuple[int, int | str], dict] = {}
    todo = []
    for t, k in jobs:
        done = _load_done(config, t, k)
        if done is None:
            todo.append((t, k))
        else:
            results[(t, k)] = done
    emit({"type": "start", "trials": config.trials, "kinds": list(config.kinds),
          "jobs": len(jobs), "done": len(results)})

    def finish(t: int, k: str, result: dict) -> None:
        results[(t, k)] = result
        write_atomic(_trial_path(config, t, k), json.dumps(
            {"key": config.key(), "result": result}).encode())
        emit({"type": "trial", "trial": t, "kind": k, "done": len(results), "jobs": len(jobs),
              "val_loss": result["curves"][OVERALL][-1], "seconds": result["seconds"]})

    if map_units is not None:
        units = [(config.trial_config(t, k).to_dict(),) for t, k in todo]
        for i, result in map_units(run_trial, units, gpu=True):
            finish(*todo[i], result)
    elif config.jobs == 1:
        for t, k in todo:
            finish(t, k, run_trial(config.trial_config(t, k).to_dict()))
    else:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 2
        threads = max(1, cores // config.jobs)
        with ProcessPoolExecutor(config.jobs, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(run_trial, config.trial_config(t, k).to_dict(), threads): (t, k)
                       for t, k in todo}
            for fut in as_completed(futures):
                finish(*futures[fut], fut.result())
    summary = summarize(config, results)
    if config.route_set is not None:
        from multinet.experiment_loop import closed_loop

        summary.update(closed_loop(config, results, emit, name_run, map_units))
    write_results(config, summary)
    emit({"type": "done", "out_dir": config.out_dir, "delta_loss_percent": summary["delta"]})
    return summary


def summarize(config: ExperimentConfig, results: dict) -> dict:
    """Mean and 95% CI per kind, mode and epoch; ΔLoss% and overlaps per mode and baseline."""
    modes = (*config.train.mode_names, OVERALL)
    curves = {k: {m: curve_ci([results[(t, k)]["curves"][m] for t in range(config.trials)])
                  for m in modes} for k in config.kinds}
    delta: dict[str, dict] = {}
    for base in (k for k in config.kinds if k != "multinet"):
        for m in modes:
            mn = [results[(t, "multinet")]["curves"][m][-1] for t in range(config.trials)]
            bl = [results[(t, base)]["curves"][m][-1] for t in range(config.trials)]
            a, b = mean_ci(mn), mean_ci(bl)
            paired = [delta_loss_percent(y, x) for x, y in zip(mn, bl, strict=True)
                      if x is not None and y is not None]
            delta.setdefault(base, {})[m] = {
                "multinet": a, "baseline": b,
                "delta_loss_percent": delta_loss_percent(b[0], a[0]),
                "paired_delta_loss_percent": mean_ci(paired),
                "multinet_lower": a[0] < b[0], "intervals_overlap": intervals_overlap(a, b),
            }
    return {
        "config": {"trials": config.trials, "kinds": list(config.kinds),
                   "base_seed": config.base_seed, "train": config.train.to_dict(),
                   "route_set": config.route_set, "references": list(config.references)},
        "parameters": parameter_counts(config.train.mode_names),
        "epochs": config.train.epochs, "modes": list(modes), "curves": curves, "delta": delta,
        "trials": {f"{t}-{k}": r for (t, k), r in sorted(results.items())},
        "provenance": _provenance(results),
    }


def _provenance(results: dict) -> dict:
    """The labels the trials learned from (multinet.provenance.snapshot): the first trial's,
    and whether every trial saw the same (a resumed experiment may mix older trials in)."""
    snaps = [r.get("provenance") or {} for _, r in sorted(results.items())]
    first = snaps[0] if snaps else {}
    return {**first, "trials_agree": all(s.get("digest") == first.get("digest") for s in snaps)}


def _csv(rows: list[list]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue().encode()


def _clean(x: object) -> object:
    """JSON has no NaN: undefined intervals become null."""
    if isinstance(x, float) and math.isnan(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write_results(config: ExperimentConfig, summary: dict) -> list[Path]:
    """experiment.json, curves.csv, trials.csv, delta.csv and the PNG plots, all atomic."""
    out = Path(config.out_dir)
    files = {"experiment.json": json.dumps(_clean(summary), indent=1).encode()}
    rows: list[list] = [["kind", "mode", "epoch", "mean", "ci95_low", "ci95_high", "trials"]]
    for k, per_mode in summary["curves"].items():
        for m, c in per_mode.items():
            rows += [[k, m, e + 1, c["mean"][e], c["low"][e], c["high"][e], c["n"]]
                     for e in range(len(c["mean"]))]
    files["curves.csv"] = _csv(rows)
    rows = [["trial", "kind", "seed", "mode", "epoch", "val_loss"]]
    for name, r in summary["trials"].items():
        for m, curve in r["curves"].items():
            rows += [[name.split("-")[0], r["kind"], r["seed"], m, e + 1, v]
                     for e, v in enumerate(curve)]
    files["trials.csv"] = _csv(rows)
    rows = [["baseline", "mode", "multinet_mean", "baseline_mean", "delta_loss_percent",
             "paired_delta_mean", "paired_delta_low", "paired_delta_high", "intervals_overlap"]]
    for base, per_mode in summary["delta"].items():
        rows += [[base, m, d["multinet"][0], d["baseline"][0], d["delta_loss_percent"],
                  *d["paired_delta_loss_percent"], d["intervals_overlap"]]
                 for m, d in per_mode.items()]
    files["delta.csv"] = _csv(rows)
    for m in summary["modes"]:
        files[f"loss_{m}.png"] = plot_mode(summary, m)
    files["table2.png"] = plot_table2(summary)
    if "autonomy" in summary:  # the closed-loop half (multinet.experiment_loop)
        from multinet.experiment_loop import (
            autonomy_rows,
            correlation_rows,
            plot_scatter,
            plot_table,
        )

        rows = autonomy_rows(summary)
        files["autonomy.csv"] = _csv(rows)
        files["correlation.csv"] = _csv(correlation_rows(summary))
        files["table3.png"] = plot_table(
            f"Autonomy % (mean [95% CI]) on {summary['route_set']['label']}", rows[0][:2] +
            ["autonomy %"], [[r[0], r[1], _ci_text(r[2:5], 1)] for r in rows[1:]])
        files["scatter.png"] = plot_scatter(summary, COLORS, LABELS)
    for name, data in files.items():
        write_atomic(out / name, data)
    return [out / name for name in files]


COLORS = {"multinet": "#1f77b4", "mtl": "#d62728", "branched": "#2ca02c"}
LABELS = {"multinet": "MultiNet", "mtl": "MTL (one net per mode)", "branched": "Branched"}


def _ci_text(v: list, digits: int) -> str:
    mean, low, high = (None if x is None or (isinstance(x, float) and math.isnan(x)) else x
                       for x in v)
    if mean is None:
        return "-"
    return f"{mean:.{digits}f}" if low is None else \
        f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def plot_table2(summary: dict) -> bytes:
    """The paper's Table 2: final validation loss per mode, MultiNet and each baseline, ΔLoss%."""
    from multinet.experiment_loop import plot_table

    rows = []
    for base, per_mode in summary["delta"].items():
        for m, d in per_mode.items():
            delta = d["delta_loss_percent"]
            rows.append([m, _ci_text(d["multinet"], 5), f"{LABELS.get(base, base)}: "
                         + _ci_text(d["baseline"], 5),
                         "-" if delta is None or math.isnan(delta) else f"{delta:+.1f}"])
    return plot_table(f"Validation loss after {summary['epochs']} epochs, mean [95% CI] over "
                      f"{summary['config']['trials']} trials",
                      ["mode", "MultiNet", "baseline", "ΔLoss %"], rows)


def plot_mode(summary: dict, mode: str) -> bytes:
    """Validation loss against epoch with 95% CI bands, one line per kind: PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    for kind, per_mode in summary["curves"].items():
        c = per_mode[mode]
        epochs = list(range(1, len(c["mean"]) + 1))
        mean = [math.nan if v is None else v for v in c["mean"]]
        ax.plot(epochs, mean, color=COLORS.get(kind), label=LABELS.get(kind, kind), marker=".")
        ax.fill_between(epochs, c["low"], c["high"], color=COLORS.get(kind), alpha=0.2)
    n = next(iter(summary["curves"].values()))[mode]["n"]
    title = "all modes" if mode == OVERALL else f"{mode} mode"
    ax.set(xlabel="epoch", ylabel="validation loss (MSE, 10th steer & motor)",
           title=f"Validation loss, {title} (mean, 95% CI, {n} trials)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
