"""Cost of one label edit as edits pile up: at the 1st, the 1,000th and the 10,000th edit.

One edit is what the server does for `POST /runs/NAME/labels/edits` and the page's next read:
`apply_edit` (lock, load, check the version, append, fold, atomic save with fsync) and then
`load_labels` + `apply_to` (the effective modes). Real run file, real sidecar, a temporary folder.

    python benchmarks/labels_bench.py [--frames 3000] [--at 1 1000 10000] [--window 20]
    python benchmarks/labels_bench.py --no-fold --at 1 1000 2000   # every edit kept, as before

Prints ms per edit around each point and its ratio to the baseline: an edit, timed in the same
moments, on a second run whose sidecar holds one edit (it is undone after each), so a machine
busy with other work (fsync times swing 3x here) moves both numbers, not the ratio. Folding keeps
the ratio near 1; without it the cost grows with the number of edits.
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
    with RunWriter(path, source="labels_bench") as w:
        for i in range(n):
            w.append(frame, frame, timestamp=i / 30, steer=0.5, motor=0.5, behavioral=i * 3 // n)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--at", type=int, nargs="+", default=[1, 1000, 10000])
    parser.add_argument("--window", type=int, default=20, help="edits timed around each point")
    parser.add_argument("--no-fold", action="store_true", help="keep every edit (the old way)")
    args = parser.parse_args()

    from multinet import labels
    from multinet.runs import Run

    depth = 10**9 if args.no_fold else labels.UNDO_DEPTH
    rng = np.random.default_rng(0)
    windows = {k for point in args.at for k in range(point, point + args.window)}
    with tempfile.TemporaryDirectory() as tmp:
        run = Run(_write_run(Path(tmp) / "bench.h5", args.frames))
        fresh = Run(_write_run(Path(tmp) / "fresh.h5", args.frames))
        versions, times, baseline = {run.path: 0, fresh.path: 0}, {}, {}
        for k in range(1, max(args.at) + args.window):
            edit = _random_edit(rng, args.frames)
            times[k] = _timed_edit(labels, run, edit, versions, depth)
            if k in windows:  # the baseline, at the same moment: an edit on a 1-edit sidecar
                baseline[k] = _timed_edit(labels, fresh, edit, versions, depth)
                versions[fresh.path] = labels.undo_edit(fresh, version=versions[fresh.path]).version
        sidecar = labels.labels_path(run.path).stat().st_size
        run.close()
        fresh.close()
    for point in args.at:
        span = range(point, point + args.window)
        ms = 1000 * float(np.median([times[k] for k in span]))
        base = 1000 * float(np.median([baseline[k] for k in span]))
        print(f"edit {point:>6}: {ms:7.2f} ms per edit (median of {args.window}), baseline "
              f"{base:6.2f} ms, ratio {ms / base:5.2f}")
    print(f"sidecar after {max(args.at) + args.window - 1} edits: {sidecar} bytes"
          + (" (every edit kept)" if args.no_fold else f" (undo depth {depth})"))
    return 0


def _random_edit(rng: np.random.Generator, frames: int) -> tuple[int, int, int]:
    start = int(rng.integers(0, frames - 1))
    return start, min(frames, start + int(rng.integers(1, 300))), int(rng.integers(0, 3))


def _timed_edit(labels, run, edit: tuple[int, int, int], versions: dict, depth: int) -> float:
    """Seconds for one edit and the read of the effective modes that follows it."""
    t0 = time.perf_counter()
    version = versions[run.path]
    versions[run.path] = labels.apply_edit(run, *edit, version=version, undo_depth=depth).version
    labels.load_labels(run).apply_to(run.behavioral)
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
