"""Learning curves per recipe: samples seen -> validation loss / the mode's constant, per mode.

    python benchmarks/learning_curves.py WORKSPACE [--samples 24000] [--every 4000]
        [--recipes adadelta,adadelta-z,adamw,adamw-z] [--kind multinet] [--png curves.png]

WORKSPACE holds runs/ (e.g. `multinet-view sample --out /tmp/curves --minutes 15`). Each recipe
trains the same net on the same split and batches (seed 0, batch 64, mode-balanced), validating
every `--every` samples; the table gives the ratio per mode at each point, the PNG one panel
per mode. Recipes: adadelta (the paper's, lr 0.1, output at the mean), adadelta-z (the same
with z-scored targets), adamw (AdamW 1e-3, 5 % warm-up + cosine), adamw-z (with z-scores),
and --stride 3 (the targets 3 frames apart, the paper's code) as a separate run.
Run niced on a shared machine; it takes ~samples / 60 s per recipe on 2 free cores.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from multinet.learning_curves import learning_curve
from multinet.moments import MomentConfig
from multinet.train import TrainConfig

RECIPES = {
    "adadelta": dict(optimizer="adadelta", lr=0.1, schedule="constant", target_scaling="none"),
    "adadelta-z": dict(optimizer="adadelta", lr=0.1, schedule="constant",
                       target_scaling="zscore"),
    "adamw": dict(optimizer="adamw", lr=1e-3, schedule="cosine", target_scaling="none"),
    "adamw-z": dict(optimizer="adamw", lr=1e-3, schedule="cosine", target_scaling="zscore"),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("workspace", type=Path)
    p.add_argument("--samples", type=int, default=24000)
    p.add_argument("--every", type=int, default=4000)
    p.add_argument("--recipes", default="adadelta,adadelta-z,adamw,adamw-z")
    p.add_argument("--kind", default="multinet", choices=["multinet", "mtl", "branched"])
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--flip", action="store_true", help="mirrored moments in training")
    p.add_argument("--segment-frames", type=int, default=300, help="split unit (300)")
    p.add_argument("--val-fraction", type=float, default=0.1, help="validation share (0.1)")
    p.add_argument("--png", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    folder = a.workspace / "runs" if (a.workspace / "runs").is_dir() else a.workspace
    runs = tuple(str(r) for r in sorted(folder.rglob("*.h5")))
    base = TrainConfig(runs=runs, kind=a.kind, batch_size=a.batch_size, output_init="mean",
                       save=False, seed=0, threads=1,
                       moments=MomentConfig(flip=a.flip, segment_frames=a.segment_frames,
                                            val_fraction=a.val_fraction))
    curves: dict[str, list[dict]] = {}
    for name in a.recipes.split(","):
        t0 = time.perf_counter()
        curves[name] = learning_curve(replace(base, **RECIPES[name]), samples=a.samples,
                                      every=a.every)
        print(f"{name}: {time.perf_counter() - t0:.0f} s", flush=True)
    modes = base.mode_names
    print("\n| recipe | samples | " + " | ".join(f"{m} val/constant" for m in modes) + " |")
    print("|---|---:|" + "---:|" * len(modes))
    for name, points in curves.items():
        for pt in points:
            cells = " | ".join("-" if pt["ratio_per_mode"][m] is None
                               else f"{pt['ratio_per_mode'][m]:.2f}" for m in modes)
            print(f"| {name} | {pt['samples']} | {cells} |")
    if a.json:
        a.json.write_text(json.dumps(curves, indent=1))
    if a.png:
        plot(curves, modes, a.png)


def plot(curves: dict[str, list[dict]], modes: tuple[str, ...], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(modes), figsize=(4 * len(modes), 3.2), sharey=True)
    for ax, mode in zip(axes, modes, strict=True):
        for name, points in curves.items():
            xs = [pt["samples"] for pt in points if pt["ratio_per_mode"][mode] is not None]
            ys = [pt["ratio_per_mode"][mode] for pt in points
                  if pt["ratio_per_mode"][mode] is not None]
            ax.plot(xs, ys, marker="o", label=name)
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.axhline(0.5, color="grey", lw=0.8, ls="--")
        ax.set_title(mode)
        ax.set_xlabel("samples seen")
    axes[0].set_ylabel("val loss / mode's constant")
    axes[-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
