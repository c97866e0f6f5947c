"""Cost of exclusions where they are paid: indexing a run's moments, and saving an exclusion.

`index_run` (what every Dataset, evaluate and `/scores` call per run) reads the labels and, with
exclusions, builds the excluded mask and drops the moments touching it. A sidecar holding 300
exclusion edits (folded as the sidecar folds them) is timed against the same run with no sidecar,
and an exclusion save (`exclude_frames`, lock, load, append, fold, atomic save) against a mode
edit (`apply_edit`) on the same sidecar, alternating, so a busy machine moves both, not the ratio.

    python benchmarks/exclusions_bench.py [--frames 18000] [--repeats 30]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _write_run(path: Path, n: int) -> Path:
    from multinet.runs import RunWriter

    frame = np.zeros((94, 168, 3), np.uint8)
    with RunWriter(path, source="exclusions_bench") as w:
        for i in range(n):
            w.append(frame, frame, timestamp=i / 30, steer=0.5, motor=0.5, behavioral=i * 3 // n)
    return path


def _median_ms(fn, repeats: int) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * float(np.median(times))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=18000)  # ten minutes at 30 Hz
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()

    from multinet import labels
    from multinet.moments import MomentConfig, index_run
    from multinet.runs import Run

    rng = np.random.default_rng(0)
    config = MomentConfig()
    with tempfile.TemporaryDirectory() as tmp:
        plain = _write_run(Path(tmp) / "plain.h5", args.frames)
        marked = _write_run(Path(tmp) / "marked.h5", args.frames)
        with Run(marked) as run:
            version = 0
            for _ in range(300):
                start = int(rng.integers(0, args.frames - 1))
                stop = min(args.frames, start + int(rng.integers(1, 120)))
                version = labels.exclude_frames(run, start, stop, "glare", version=version).version
            excluded = int(labels.load_labels(run).excluded().sum())
        index_plain = _median_ms(lambda: index_run(plain, config, "train"), args.repeats)
        index_marked = _median_ms(lambda: index_run(marked, config, "train"), args.repeats)
        exclude_ms, mode_ms = [], []
        with Run(marked) as run:
            for _ in range(args.repeats):
                start = int(rng.integers(0, args.frames - 10))
                v = labels.load_labels(run).version
                t0 = time.perf_counter()
                labels.exclude_frames(run, start, start + 10, "glare", version=v)
                exclude_ms.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                labels.apply_edit(run, start, start + 10, 1, version=v + 1)
                mode_ms.append(time.perf_counter() - t0)
    ex, mo = 1000 * float(np.median(exclude_ms)), 1000 * float(np.median(mode_ms))
    print(f"index_run, {args.frames} frames: {index_marked:.2f} ms with 300 exclusions "
          f"({excluded} frames out), {index_plain:.2f} ms without; ratio "
          f"{index_marked / index_plain:.2f}")
    print(f"save: exclusion {ex:.2f} ms, mode edit {mo:.2f} ms (medians of {args.repeats}); "
          f"ratio {ex / mo:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
