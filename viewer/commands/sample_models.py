"""`multinet-view sample-models OUT`: generate a training set, then train the sample models.

One resumable command (docs/TRAINING.md, "The sample models"): OUT/runs gets `--minutes` of
expert driving in one-minute runs, each in its own world (every mode, every lighting and
ground, every fifth run switching mode half way); then MultiNet, the three MTL networks and
the branched net train on it with the chosen recipe into OUT/models. Killed at any point, the
same command goes on: run files are written atomically and skipped when present, each training
resumes from its state file, and OUT/sample-models.json records the trainings that finished.
Last, OUT/shipped gets int8-weight copies of the checkpoints: the files sample_data/models holds.
Keep OUT outside the repository: an hour of driving is ~600 MB.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from viewer.commands import CommandError

HELP = "generate a simulated training set and train MultiNet, MTL and branched on it (resumable)"
RUN_SECONDS = 60.0
KINDS = ("multinet", "mtl", "branched")
CONDITIONS = ("day", "evening", "night", "day-wet", "evening-mud", "night-wet", "day-mud",
              "evening-wet", "night-mud")
MODES = ("direct", "follow", "furtive")
STATE = "sample-models.json"
SHIPPED = "shipped"  # OUT/shipped: the int8-weight copies sample_data/models holds


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("out", type=Path, metavar="OUT", help="folder for runs/ and models/")
    p.add_argument("--minutes", type=float, default=60.0,
                   help="minutes of expert driving to generate (default 60)")
    p.add_argument("--samples", type=int, default=60000,
                   help="moments each network sees (default 60000; MTL: each of its three)")
    p.add_argument("--epochs", type=int, default=5, help="validations along the way (default 5)")
    p.add_argument("--kinds", default=",".join(KINDS), help="which to train (default all)")
    p.add_argument("--seed", type=int, default=0, help="seed of worlds, drives and training")
    p.add_argument("--quality", type=int, default=60, help="JPEG quality (default 60)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default all)")
    p.add_argument("--generate-only", action="store_true",
                   help="write the runs and stop (e.g. for benchmarks/learning_curves.py)")


def plan(minutes: float, seed: int) -> list[tuple[str, int, str, str, str | None]]:
    """(name, world seed, mode, condition, mode after half the run) for every run."""
    out = []
    for i in range(max(1, round(minutes * 60 / RUN_SECONDS))):
        mode, cond = MODES[i % 3], CONDITIONS[(i // 3) % len(CONDITIONS)]
        then = MODES[(i + 1) % 3] if i % 5 == 4 else None
        name = f"train-{i:03d}-{mode}{'-then-' + then if then else ''}-{cond}"
        out.append((name, seed * 10000 + 1000 + i, mode, cond, then))
    return out


def generate(folder: Path, args: argparse.Namespace) -> list[Path]:
    """Every planned run, skipping those already written (a run file appears whole or not)."""
    from tqdm import tqdm

    from multinet.modes import parse_behavioral
    from multinet.sim import World, drive_expert

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (name, world_seed, mode, cond, then) in enumerate(
            tqdm(plan(args.minutes, args.seed), desc="runs", unit="run")):
        path = folder / f"{name}.h5"
        paths.append(path)
        if path.exists():
            continue
        switches = [(RUN_SECONDS / 2, parse_behavioral(then))] if then else []
        drive_expert(World.generate(world_seed, cond), parse_behavioral(mode),
                     seconds=RUN_SECONDS, out_path=path, seed=args.seed * 10000 + i,
                     jpeg_quality=args.quality, switches=switches)
    return paths


def recipe_config(runs: list[Path], models: Path, kind: str, args: argparse.Namespace):  # noqa: ANN201
    """The chosen recipe (docs/TRAINING.md): AdamW 1e-3, warm-up + cosine, z-scored targets,
    outputs started at the mean, mirrored moments; float16 checkpoints of each network's best
    epoch (the furtive MTL network's validation loss rose after its first, docs/TRAINING.md)."""
    from multinet.moments import MomentConfig
    from multinet.train import TrainConfig

    every = max(64, args.samples // args.epochs)
    return TrainConfig(
        runs=tuple(str(p) for p in runs), models_dir=str(models), name=f"{kind}-sample",
        kind=kind, epochs=args.epochs, moments_per_epoch=every, batch_size=64,
        seed=args.seed, optimizer="adamw", lr=1e-3, schedule="cosine",
        target_scaling="zscore", output_init="mean", moments=MomentConfig(flip=True),
        checkpoint_dtype="float16", keep="best", threads=args.threads)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.checkpoints import write_atomic
    from multinet.train import TrainError, train

    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    if not kinds or any(k not in KINDS for k in kinds):
        raise CommandError(f"--kinds must name some of {', '.join(KINDS)}, got {args.kinds!r}")
    if not 3 <= args.minutes <= 1200 or args.samples < 64 or args.epochs < 1:
        raise CommandError("--minutes must be 3..1200 (a run per mode at least), --samples >= "
                           "64, --epochs >= 1")
    state_path = args.out / STATE
    done = json.loads(state_path.read_text())["done"] if state_path.exists() else []
    runs = generate(args.out / "runs", args)
    if args.generate_only:
        print(f"{len(runs)} runs in {args.out / 'runs'}")
        return 0
    for kind in kinds:
        if kind in done:
            continue
        config = recipe_config(runs, args.out / "models", kind, args)
        bar = tqdm(desc=f"{kind}-sample", unit="step")

        def on_event(e: dict, bar: tqdm = bar, kind: str = kind) -> None:
            if e["type"] == "start":
                bar.reset(total=e["steps"] * e["epochs"])
                bar.update(e["epoch"] * e["steps"] + e["step"])
            elif e["type"] == "step":
                bar.update(1)
            elif e["type"] == "epoch":
                bar.write(f"{kind} epoch {e['epoch']}/{e['epochs']}: val {e['val_loss']}")

        try:
            train(config, on_event)
        except TrainError as e:
            raise CommandError(str(e)) from None
        finally:
            bar.close()
        done.append(kind)
        write_atomic(state_path, json.dumps({"done": done}).encode())
    shipped = ship(args.out / "models", args.out / SHIPPED, done)
    print(f"sample models in {args.out / 'models'}: {', '.join(done)}; with int8 weights (what "
          f"sample_data/models holds) in {args.out / SHIPPED}: {len(shipped)} files")
    return 0


def ship(models: Path, out: Path, kinds: list[str]) -> list[Path]:
    """Int8-weight copies of the trained checkpoints (`multinet.checkpoints.int8_weights`):
    the five networks in float16 are 22 MB, past the repository's 20 MB for models."""
    import torch

    from multinet.checkpoints import requantize_checkpoint

    written = []
    for kind in kinds:
        for src in sorted(models.glob(f"{kind}-sample*.safetensors")):
            requantize_checkpoint(src, out / src.name, torch.int8)
            written.append(out / src.name)
    return written
