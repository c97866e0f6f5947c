"""Time the .rrd export of a 10,000-frame run against reading that run's frames.

    python benchmarks/export_bench.py [--frames 10000] [--models 2] [--keep DIR]

Makes a JPEG run with RunWriter (textured frames, so the JPEGs are of a real run's size, with
mode segments and corrections), then in this one process times:
  baseline  reading every stored JPEG frame of both cameras (`Run.jpeg`), the least any export
            must do;
  export    `export_rrd` with `--models` models' (N, 20) predictions (random, since the model
            does not change what is logged), and `rerun rrd verify` on the result (not timed).
Prints seconds and the ratio export / baseline. Goal: export <= 15 s for 10,000 frames.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from multinet.runs import Run, RunWriter
from viewer.rerun_view import export_rrd
from viewer.rerun_web import rerun_executable


def make_run(path: Path, n: int) -> Path:
    rng = np.random.default_rng(0)
    coarse = rng.integers(0, 256, (12, 21, 3)).astype(np.float32)  # blobs, like a rendered scene
    base = np.kron(coarse, np.ones((8, 8, 1)))[:94, :168].astype(np.uint8)
    base = (base + rng.integers(0, 12, base.shape)).astype(np.uint8)  # and some fine texture
    yy = np.linspace(0, 1, 94)[:, None, None]
    behavioral = (np.arange(n) // 900) % 3
    operation = np.where((np.arange(n) % 1200) < 60, 2, 1)
    with RunWriter(path, encoding="jpeg", source="bench") as w:
        for i in range(n):
            shift = (i * 2) % 168
            img = np.roll(base, shift, axis=1)
            left = (img * (0.5 + 0.5 * yy)).astype(np.uint8)
            right = np.roll(left, 6, axis=1)
            w.append(left, right, timestamp=i / 30, steer=0.5 + 0.3 * np.sin(i / 50),
                     motor=0.6, behavioral=int(behavioral[i]), operation=int(operation[i]))
    return path


def read_frames(path: Path) -> int:
    total = 0
    with Run(path) as run:
        for i in range(len(run)):
            total += len(run.jpeg(i, "left")) + len(run.jpeg(i, "right"))
    return total


def bench_inputs(frames: int, models: int, keep: Path | None,
                 prefix: str) -> tuple[Path, Path, dict[str, np.ndarray]]:
    """(folder, the bench run, models' random (N, 20) predictions), the run made once."""
    folder = keep or Path(tempfile.mkdtemp(prefix=prefix))
    folder.mkdir(parents=True, exist_ok=True)
    run_path = folder / f"bench_{frames}.h5"
    if not run_path.exists():
        t = time.perf_counter()
        make_run(run_path, frames)
        print(f"made {run_path} ({run_path.stat().st_size / 1e6:.1f} MB) "
              f"in {time.perf_counter() - t:.1f} s")
    rng = np.random.default_rng(1)
    return folder, run_path, {f"model_{k}": rng.uniform(0.3, 0.7, (frames, 20))
                              for k in range(models)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--models", type=int, default=2)
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep the run and .rrd in")
    args = ap.parse_args()
    folder, run_path, preds = bench_inputs(args.frames, args.models, args.keep, "export_bench_")

    t = time.perf_counter()
    nbytes = read_frames(run_path)
    baseline = time.perf_counter() - t
    out = folder / f"bench_{args.frames}.rrd"
    t = time.perf_counter()
    export_rrd(run_path, out, predictions=preds, overwrite=True)
    export = time.perf_counter() - t
    verify = subprocess.run([str(rerun_executable()), "rrd", "verify", str(out)],
                            capture_output=True, text=True)
    print(f"frames {args.frames}, JPEG {nbytes / 1e6:.1f} MB, models {args.models}")
    print(f"baseline (read all frames)  {baseline:6.2f} s")
    print(f"export_rrd                  {export:6.2f} s  ({out.stat().st_size / 1e6:.1f} MB)")
    print(f"ratio export / baseline     {export / baseline:6.1f}x   goal: export <= 15 s")
    print(f"rerun rrd verify: {'ok' if verify.returncode == 0 else 'FAILED ' + verify.stderr}")


if __name__ == "__main__":
    main()
