"""Workspaces for the experiment's tests and benchmarks.

`make_experiment_workspace`: one simulated expert run per mode (the real simulator and
RunWriter), short enough that the smoke preset trains and drives in minutes.
`make_tiny_workspace`: two 60-frame synthetic runs for TINY_EXPERIMENT, the smallest experiment
the project runs (seconds a training), shared by the `--ray` parity test and
benchmarks/cluster_bench.py so the figures there are of the experiment the test holds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from multinet.modes import BehavioralMode
from multinet.runs import RunWriter
from multinet.sim import World, drive_expert

# the smoke preset on these runs, as a command line after `multinet-view`
SMOKE_ARGS = ["--preset", "smoke", "--segment-frames", "60", "--val-fraction", "0.25"]

# 2 trials x (MultiNet, MTL) x 2 epochs of 12 moments, one thread: the tiny experiment of
# tests/integration/test_train_cli.py. No closed loop: with 16 smoke drives the --ray parity
# test took 6 minutes under a load average of 20, without them 13-23 s at 3-6;
# test_cluster's drives test holds the drives' parity on their own
TINY_EXPERIMENT = ["--trials", "2", "--epochs", "2", "--batch-size", "6",
                   "--moments-per-epoch", "12", "--segment-frames", "30", "--val-fraction", "0.5",
                   "--threads", "1"]


def make_experiment_workspace(root: Path, seconds: float = 12.0) -> Path:
    """root/runs/<mode>.h5 for every mode, on world 0 (the route sets' first world)."""
    world = World.generate(0)
    (root / "runs").mkdir(parents=True, exist_ok=True)
    for k, mode in enumerate(BehavioralMode):
        out = root / "runs" / f"{mode.name.lower()}.h5"
        drive_expert(world, mode, seconds=seconds, out_path=out, seed=k, start_s=40.0 * k,
                     jpeg_quality=60)
    return root


def _frame(i: int, camera: int) -> np.ndarray:
    """A 94x168 frame that changes with the frame and camera (flat colours, JPEG-safe)."""
    img = np.empty((94, 168, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = (i * 7) % 256, 60 + 120 * camera, (i * 3 + 40) % 256
    return img


def make_tiny_workspace(root: Path) -> Path:
    """root/runs/run0.h5, run1.h5: 60 frames each, the mode changing every 5 frames (as
    tests/integration/test_train_cli.py's workspace), so a 30-frame split holds every mode."""
    (root / "runs").mkdir(parents=True, exist_ok=True)
    for r in range(2):
        with RunWriter(root / "runs" / f"run{r}.h5", encoding="raw", source="test") as w:
            for i in range(60):
                mode = (i // 5 + r) % 3
                w.append(_frame(i, 0), _frame(i, 1), timestamp=i / 30.0,
                         steer=0.5 + 0.3 * math.sin(i / 7.0 + r), motor=0.55 + 0.1 * mode,
                         behavioral=mode, operation=0)
    return root


def experiment_numbers(root: Path, name: str) -> dict:
    """What an experiment found, without what depends on where or how fast it ran.

    Per trial and kind: the seed, the validation loss per mode and epoch, the training loss;
    the summary's curves and ΔLoss%; with drives, Table 3 (autonomy per kind and mode), each
    model's autonomy and drives (route, autonomy, takeovers) and the correlations. Left out:
    seconds, drive run names and paths (they carry the experiment's name).
    """
    doc = json.loads((root / "results" / name / "experiment.json").read_text())
    out: dict = {
        "trials": {k: {f: t[f] for f in ("kind", "seed", "curves", "train_loss", "provenance")}
                   for k, t in doc["trials"].items()},
        "curves": doc["curves"], "delta": doc["delta"],
    }
    if "autonomy" in doc:
        out["autonomy"] = doc["autonomy"]
        out["correlation"] = doc["correlation"]
        out["models"] = {
            n: {"autonomy": m["autonomy"], "val_loss": m.get("val_loss"),
                "drives": {mode: [{k: d[k] for k in ("route", "autonomy", "takeovers")}
                                  for d in ds] for mode, ds in m["drives"].items()}}
            for n, m in doc["models"].items()}
    return out
