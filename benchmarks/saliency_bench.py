"""Saliency cost per moment, all three modes, against the prediction of the same moment.

Measured in one process on real moments of a sample run, with the shipped sample models:
  predict     the moment under every mode, one batched forward pass (`Predictor`): the baseline
  saliency    `multinet.saliency.moment_saliency`: gradient x input for both outputs under every
              mode (one forward and one backward pass of 2 x M copies; MTL: M of 2 copies)
  occlusion   what the alternative would cost: one forward pass of 4 images x an 8 x 8 grid of
              patches = 256 occluded copies, for ONE mode (the maps need that per mode)

    python benchmarks/saliency_bench.py --moments 10
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
RUN = "sim-01-direct-day-expert"


def _time(fn, repeat: int) -> float:  # noqa: ANN001
    """Median seconds of `repeat` calls after one warm-up."""
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--moments", type=int, default=10, help="moments timed (frames 100, 130, ...)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    from multinet.checkpoints import list_models, load_predictor
    from multinet.moment_images import MomentImages
    from multinet.moments import INPUT_SHAPE
    from multinet.runs import Run
    from multinet.saliency import moment_saliency

    frames = [100 + 30 * i for i in range(args.moments)]
    xs = []
    with Run(SAMPLE / "runs" / f"{RUN}.h5") as run:
        images = MomentImages(run)
        for t in frames:
            x = torch.empty(INPUT_SHAPE)
            images.write(t, x)
            xs.append(x)
    print(f"{args.moments} moments of {RUN}, torch threads {torch.get_num_threads()}, "
          f"{args.device}")
    print(f"{'model':18} {'predict 3 modes':>16} {'saliency 3 modes':>17} {'ratio':>6} "
          f"{'occlusion 1 mode':>17}")
    for info in list_models(SAMPLE / "models"):
        predictor = load_predictor(info, args.device)
        p_ms, s_ms, occ_ms = _bench(predictor, xs, moment_saliency)
        print(f"{info.name:18} {p_ms:13.1f} ms {s_ms:14.1f} ms {s_ms / p_ms:5.1f}x "
              f"{occ_ms:14.1f} ms")


def _bench(predictor, xs: list, moment_saliency) -> tuple[float, float, float]:  # noqa: ANN001
    """Median ms of: predicting a moment under every mode, its saliency, and 256 occlusions."""
    modes = torch.arange(len(predictor.modes))
    pred, sal = [], []
    for x in xs:
        batch = x[None].expand(len(modes), -1, -1, -1)
        pred.append(_time(lambda b=batch: predictor(b, modes), 3))
        sal.append(_time(lambda x=x: moment_saliency(predictor, x), 3))
    occluded = xs[0][None].repeat(256, 1, 1, 1)  # 4 images x 8 x 8 patches, one mode
    occ = _time(lambda: predictor(occluded, torch.zeros(256, dtype=torch.int64)), 1)
    return statistics.median(pred) * 1e3, statistics.median(sal) * 1e3, occ * 1e3

if __name__ == "__main__":
    main()
