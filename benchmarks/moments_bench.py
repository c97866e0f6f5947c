"""Data moments per second: the Dataset against a plain h5py read-and-decode loop.

Makes a realistic run in a temporary folder (smooth road-like frames with a little texture,
JPEG as RunWriter writes by default, three behavioral modes), then times, on the same
mode-equalized moments:

1. baseline: a plain loop that reads each moment's four JPEG frames from h5py and decodes them;
2. the Dataset in one process, whole batches (`MomentDataset.batch`) and one moment at a time;
3. a DataLoader with 2 workers, fetching whole batches (`moment_loader`) and the default
   per-moment collation (`batch_sampler=`, which goes through `__getitems__`);
4. a sequential pass (validation order), where neighbouring moments share frames.

and prints moments/s, the ratio to the baseline, and the bytes per frame on disk.
Run: python benchmarks/moments_bench.py [--frames 3000] [--batches 24] [--batch-size 64]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import h5py
import numpy as np
import simplejpeg
import torch

from multinet.moments import MomentDataset, moment_loader
from multinet.runs import RunWriter
from multinet.sampling import ModeBalancedBatchSampler

HEIGHT, WIDTH = 94, 168


def road_frame(i: int, camera: int, texture: np.ndarray) -> np.ndarray:
    """A sky, a ground and a winding path that drifts with i; mild texture so JPEG works."""
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    horizon = 35.0
    sky = yy < horizon
    img = np.empty((HEIGHT, WIDTH, 3), np.float32)
    img[..., 0] = np.where(sky, 120 + yy, 90 + 0.3 * yy)
    img[..., 1] = np.where(sky, 160 + 0.5 * yy, 120 + 0.2 * yy)
    img[..., 2] = np.where(sky, 220, 70)
    centre = WIDTH / 2 + 30 * np.sin(i * 0.02) + 8 * camera
    centre = centre + (yy - horizon) * 0.4 * np.sin(i * 0.01)
    img[np.abs(xx - centre) < np.clip(yy - horizon, 0, None) * 0.8] = (170, 160, 150)
    o = i % HEIGHT
    img += texture[o : o + HEIGHT, (2 * i) % WIDTH : (2 * i) % WIDTH + WIDTH, None]
    return img.clip(0, 255).astype(np.uint8)


def make_run(path: Path, n: int) -> Path:
    texture = np.random.default_rng(0).normal(0, 6, (2 * HEIGHT, 2 * WIDTH)).astype(np.float32)
    with RunWriter(path, source="moments_bench", run_id="bench") as w:
        for i in range(n):
            w.append(
                road_frame(i, 0, texture), road_frame(i, 1, texture), timestamp=i / 30,
                steer=0.5 + 0.4 * np.sin(i * 0.05), motor=0.6, behavioral=(3 * i) // n,
            )
    return path


def plain_read(path: Path, moments: np.ndarray) -> None:
    """The baseline: h5py slices of the JPEG streams and simplejpeg, nothing else."""
    with h5py.File(path, "r") as f:
        streams = [f["camera/left"], f["camera/right"]]
        offsets = [f["camera/left_offsets"][...], f["camera/right_offsets"][...]]
        for t in moments:
            for frame in (t - 1, t):
                for stream, off in zip(streams, offsets, strict=True):
                    simplejpeg.decode_jpeg(stream[off[frame] : off[frame + 1]].tobytes())


def rate(fn: Callable[[], int]) -> float:
    """Moments per second of fn, which returns how many moments it delivered."""
    start = time.perf_counter()
    n = fn()
    return n / (time.perf_counter() - start)


def consume(loader: Iterable[dict[str, torch.Tensor]], n_batches: int) -> tuple[float, float]:
    """(moments/s after the first batch, seconds to the first batch): workers start first."""
    it = iter(loader)
    start = time.perf_counter()
    next(it)
    first = time.perf_counter() - start
    start, n = time.perf_counter(), 0
    for _ in range(n_batches):
        n += len(next(it)["frame"])
    return n / (time.perf_counter() - start), first


def main() -> None:
    """Moments per second, Dataset against plain h5py, printed as a table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--batches", type=int, default=24)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)  # one process is one core; on 2 shared cores threads only contend

    with tempfile.TemporaryDirectory() as tmp:
        path = make_run(Path(tmp) / "bench.h5", args.frames)
        start = time.perf_counter()
        ds = MomentDataset([path])
        index_s = time.perf_counter() - start
        sampler = ModeBalancedBatchSampler(ds.behavioral, args.batch_size, seed=1)
        batches = list(sampler)[: args.batches]
        moments = ds.frame_index[np.concatenate(batches)]  # the same frames for every method
        n_moments = moments.size

        rows: list[tuple[str, float]] = []
        base = rate(lambda: (plain_read(path, moments), n_moments)[1])
        rows.append(("plain h5py read + decode, 1 process (baseline)", base))
        rows.append(("Dataset.batch, 1 process", rate(lambda: sum(
            len(ds.batch(b)["frame"]) for b in batches))))
        rows.append(("Dataset[i] one by one, 1 process", rate(lambda: sum(
            1 for b in batches[: max(1, len(batches) // 4)] for i in b if ds[i] is not None))))
        loader = moment_loader(ds, args.batch_size, num_workers=args.workers, seed=1)
        r, first = consume(loader, args.batches)
        rows.append((f"moment_loader, {args.workers} workers (first batch {first:.2f} s)", r))
        del loader
        default = torch.utils.data.DataLoader(
            ds, batch_sampler=ModeBalancedBatchSampler(ds.behavioral, args.batch_size, seed=1),
            num_workers=args.workers, persistent_workers=True,
        )
        r, first = consume(default, args.batches)
        rows.append((f"DataLoader(batch_sampler=), {args.workers} workers (first {first:.2f} s)",
                     r))
        del default
        val = MomentDataset([path])  # fresh readers: a sequential pass from the start
        seq = np.arange(min(len(val), args.batches * args.batch_size))
        rows.append(("Dataset.batch, sequential order, 1 process", rate(lambda: sum(
            len(val.batch(seq[i : i + args.batch_size])["frame"])
            for i in range(0, seq.size, args.batch_size)))))
        decodes = sum(r.decoded for r in val._readers.values()) / seq.size

        size = path.stat().st_size
        print(f"run: {args.frames} frames {HEIGHT}x{WIDTH} JPEG, {len(ds)} moments, "
              f"index built in {index_s * 1e3:.0f} ms, batch size {args.batch_size}")
        print(f"{'method':<62} {'moments/s':>10} {'x baseline':>10}")
        for name, value in rows:
            print(f"{name:<62} {value:>10.0f} {value / base:>10.2f}")
        print(f"sequential pass decoded {decodes:.2f} frames per moment (4 without reuse)")
        print(f"bytes per frame on disk: {size / args.frames:.0f} per stereo pair, "
              f"{size / args.frames / 2:.0f} per image (raw {HEIGHT * WIDTH * 3})")


if __name__ == "__main__":
    main()
