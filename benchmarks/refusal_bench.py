"""Cost of refusing hostile files: metadata bombs in a checkpoint and attribute bombs in a run
file, against reading a good checkpoint's metadata and validating a good run in the same process.

The tests (tests/unit/multinet/test_checkpoint_metadata.py, test_hostile_runs.py,
test_review_fixes.py, tests/integration/test_special_files.py) hold that each bomb is refused
with its limit named; how fast is a speed,
and a speed assert fails on a loaded machine while proving nothing, so it is measured here.

    python benchmarks/refusal_bench.py [--repeats 5]

Prints, per bomb, the median seconds of a refusal and its ratio to the good file's read. A
refusal within limits stays within a small multiple of the good read, whatever the bomb's size.
A labels sidecar of 600,000 edits (56 MB, issue 25: 24.6 s a request before it was refused by
its size) is timed against a good sidecar's load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _median_s(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        try:
            fn()
        except Exception:  # noqa: BLE001 - a refusal is what is timed
            pass
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _checkpoint(path: Path, text: str) -> Path:
    import safetensors.torch
    import torch

    path.write_bytes(safetensors.torch.save({"w": torch.zeros(2)}, metadata={"multinet": text}))
    return path


def main() -> int:
    from multinet.checkpoints import read_meta
    from multinet.nets import NetConfig
    from multinet.validate import validate
    from tests.hostile_files import root_attr, write_plain

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    config = NetConfig().to_dict()
    bombs = {
        "deep": "[" * 100_000 + "]" * 100_000,
        "huge": '{"a": "' + "x" * (1 << 20) + '"}',
        "input-huge": json.dumps({"kind": "multinet", "modes": ["direct", "follow", "furtive"],
                                  "config": {**config, "input_shape": [12, 9400, 16800]}}),
    }
    attrs = {
        "bracket-bomb": "[" * 100_000 + "]" * 100_000,
        "huge-json": "[" + "1," * 600_000 + "1]",
        "huge-array": np.zeros(100_000, np.float64),
    }
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        good = _checkpoint(folder / "good.safetensors", json.dumps(
            {"kind": "multinet", "modes": ["direct", "follow", "furtive"], "config": config}))
        base = _median_s(lambda: read_meta(good), args.repeats)
        print(f"checkpoint metadata: good read {base * 1e3:.2f} ms (the baseline)")
        for name, text in bombs.items():
            path = _checkpoint(folder / f"{name}.safetensors", text)
            s = _median_s(lambda p=path: read_meta(p), args.repeats)
            print(f"  {name:12s} refused in {s * 1e3:8.2f} ms  ratio {s / base:7.1f}")
        good_run = write_plain(folder / "good.h5")
        base = _median_s(lambda: validate(good_run), args.repeats)
        print(f"run files: good validate {base * 1e3:.2f} ms (the baseline)")
        for name, value in attrs.items():
            path = write_plain(folder / f"{name}.h5", edit=root_attr(value))
            s = _median_s(lambda p=path: validate(p), args.repeats)
            print(f"  {name:12s} refused in {s * 1e3:8.2f} ms  ratio {s / base:7.1f}")
        _sidecars(folder, args.repeats)
    return 0


def _sidecars(folder: Path, repeats: int) -> None:
    """A good sidecar's load against the refusal of one past MAX_SIDECAR_BYTES."""
    from multinet.labels import LabelFormatError, apply_edit, load_labels
    from multinet.runs import Run
    from tests.hostile_files import write_plain

    good, big = write_plain(folder / "labelled.h5", n=8), write_plain(folder / "big.h5", n=8)
    with Run(good) as r:
        apply_edit(r, 0, 4, 1, version=0)
    with Run(big) as r:
        run_id, frames = r.run_id, len(r)
    edits = [{"start": i % (frames - 1), "stop": i % (frames - 1) + 1, "mode": i % 3,
              "made_on": i, "at": "2026-12-22T12:00:00.000000+00:00"} for i in range(600_000)]
    big.with_name("big.labels.json").write_text(json.dumps(
        {"format": "multinet-labels", "format_version": 1, "run_id": run_id,
         "n_frames": frames, "version": len(edits), "edits": edits}))

    def load(path: Path) -> object:
        with Run(path) as r:
            return load_labels(r)

    base = _median_s(lambda: load(good), repeats)
    s = _median_s(lambda: load(big), repeats)
    try:
        load(big)
        said = "READ, not refused"
    except LabelFormatError as e:
        said = "refused: " + str(e).split(": ", 1)[-1][:60]
    print(f"labels sidecars: good load {base * 1e3:.2f} ms (the baseline)")
    print(f"  {'56 MB':12s} {said}\n  {'':12s} in {s * 1e3:8.2f} ms  ratio {s / base:7.1f}")


if __name__ == "__main__":
    raise SystemExit(main())
