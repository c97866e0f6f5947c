"""The mode-sensitivity lane of a 900-frame run against a plain whole-run prediction.

The lane needs every frame predicted under every mode the model knows (three for the sample
MultiNet) and every mode's path (`multinet.counterfactual`); a plain `predict_run` predicts
each frame in its recorded mode only. Both run here, in one process, on the same 900-frame run
(the first 900 frames of a sample run, copied with the real writer) with the shipped sample
MultiNet, so the ratio is the lane's cost in units of what the page already waits for. Three
modes' forward passes suggest about 3x less the moments' images, which are built once.
Run: python benchmarks/sensitivity_bench.py [--frames 900] [--repeat 2] [--device cpu]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"


def copy_run(source: Path, out: Path, n: int) -> Path:
    """The first n frames of a run, written again (a run of exactly n frames)."""
    from multinet.runs import Run, RunWriter

    with Run(source) as run, RunWriter(out, encoding="jpeg", source="bench",
                                       height=run.height, width=run.width) as w:
        if n > len(run):
            raise SystemExit(f"{source.name} has {len(run)} frames, fewer than {n}")
        w.set_attrs(**{k: run.attrs[k] for k in ("car", "camera") if k in run.attrs})
        for i in range(n):
            w.append(run.frame(i, "left"), run.frame(i, "right"),
                     timestamp=float(run.timestamps[i]), steer=float(run.steer[i]),
                     motor=float(run.motor[i]), behavioral=int(run.behavioral[i]))
    return out


def best(fn, repeat: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=900)
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--batch", type=int, default=64)
    args = p.parse_args()

    import torch

    from multinet.checkpoints import list_models, load_predictor
    from multinet.counterfactual import predict_run_modes, run_sensitivity, summary
    from multinet.predict import predict_run
    from multinet.runs import Run
    from multinet.trajectory import run_geometry

    info = {m.name: m for m in list_models(SAMPLE / "models")}["multinet-sample"]
    predictor = load_predictor(info, args.device)
    with tempfile.TemporaryDirectory() as tmp:
        path = copy_run(SAMPLE / "runs" / "sim-02-follow-day-wet-expert.h5",
                        Path(tmp) / "bench.h5", args.frames)
        with Run(path) as run:
            modes = np.asarray(run.behavioral, dtype=np.int64)  # names are the model's order
            geometry = run_geometry(run, 1)
        n = args.frames
        plain_s, _ = best(lambda: predict_run(predictor, path, modes, args.batch), args.repeat)

        def lane():
            values = predict_run_modes(predictor, path, n, len(info.modes), args.batch)
            return run_sensitivity(values, info.modes, geometry)

        lane_s, sens = best(lane, args.repeat)
        paths_s, _ = best(lambda: run_sensitivity(
            np.full((n, 3, 20), 0.5, np.float32), info.modes, geometry), args.repeat)
    s = summary(sens)
    print(f"device {args.device}, torch threads {torch.get_num_threads()}, {n} frames, "
          f"batch {args.batch}, best of {args.repeat}")
    print(f"plain predict_run (recorded mode): {plain_s:8.2f} s  ({n / plain_s:7.1f} frames/s)")
    print(f"sensitivity lane ({len(info.modes)} modes + paths): {lane_s:8.2f} s  "
          f"({n / lane_s:7.1f} frames/s)")
    print(f"  of which paths and distances: {paths_s * 1000:8.1f} ms")
    print(f"ratio lane / plain: {lane_s / plain_s:.2f}")
    print(f"median max metres {s['median_max_m']:.4f}, changes nothing {s['changes_nothing']:.3f}")


if __name__ == "__main__":
    main()
