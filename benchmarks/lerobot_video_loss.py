"""What `export lerobot`'s videos lose, at our crf against lerobot's own default (crf 30).

    python benchmarks/lerobot_video_loss.py [--seconds 3] [--crf 18]

Records a simulated drive (94x168 stereo, JPEG q90), exports it as a LeRobot dataset at
lerobot's crf 30 (the baseline) and at `--crf`, imports each back (multinet.importers.lerobot)
and prints, per crf: the per-frame mean absolute error against the original run's frames
(levels of 0-255; mean and worst frame, both cameras), the video bytes per frame, and the
ratios ours / baseline; then the same at our crf for each `--codec` of `export lerobot` (av1,
h264: what browsers play).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from multinet.exporters.lerobot import CODECS, export_lerobot
from multinet.importers.lerobot import plan_lerobot
from multinet.modes import BehavioralMode
from multinet.runs import Run
from multinet.sim.drive import drive_expert
from multinet.sim.world import World

LEROBOT_CRF = 30


def measure(run: Path, crf: int, tmp: Path, codec: str | None = None
            ) -> tuple[float, float, float]:
    """(mean error, worst frame's error, video bytes per frame) at this crf and codec."""
    ds = export_lerobot([run], tmp / f"crf{crf}{codec}", crf=crf, codec=codec)
    back = plan_lerobot(ds.path, tmp / f"runs{crf}{codec}")[0].write(None).path
    size = sum(p.stat().st_size for p in (ds.path / "videos").rglob("*.mp4"))
    errors = []
    with Run(run) as a, Run(back) as b:
        for camera in ("left", "right"):
            errors += [np.abs(a.frame(k, camera).astype(int) - b.frame(k, camera)).mean()
                       for k in range(len(a))]
        frames = 2 * len(a)
    return float(np.mean(errors)), float(np.max(errors)), size / frames


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--crf", type=int, default=18)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        run = drive_expert(World.generate(0), BehavioralMode.DIRECT, seconds=args.seconds,
                           out_path=tmp / "drive.h5", seed=1)
        jpeg = (run.stat().st_size) / (2 * args.seconds * 30)
        base = measure(run, LEROBOT_CRF, tmp)
        ours = measure(run, args.crf, tmp)
        codecs = {codec: measure(run, args.crf, tmp, codec) for codec in CODECS}
    for name, crf, (mean, worst, size) in (("baseline", LEROBOT_CRF, base),
                                          ("ours", args.crf, ours)):
        print(f"{name:8s} crf {crf:2d}: error {mean:.2f} levels (worst frame {worst:.2f}), "
              f"{size:.0f} bytes/frame")
    print(f"ratio ours/baseline: error {ours[0] / base[0]:.2f}, size {ours[2] / base[2]:.2f}; "
          f"the run's JPEG: {jpeg:.0f} bytes/frame")
    for codec, (mean, worst, size) in codecs.items():
        print(f"--codec {codec:4s} crf {args.crf}: error {mean:.2f} levels (worst frame "
              f"{worst:.2f}), {size:.0f} bytes/frame")


if __name__ == "__main__":
    main()
