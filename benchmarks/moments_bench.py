"""Data moments per second: the Dataset against a plain h5py read-and-decode loop.

Makes a realistic run in a temporary folder (smooth road-like frames with a little texture,
JPEG as RunWriter writes by default, three behavioral modes), then times, on the same
mode-equalized moments:

1. baseline: a plain loop that reads each moment's four JPEG frames from h5py and decodes them;
2. the Dataset in one process, whole batches (`MomentDataset.batch`) and one moment at a time;
3. a DataLoader with 2 workers, fetching whole batches (`moment_loader`), the same with uint8
   images (scaled on the consumer's GPU), and the default per-moment collation
   (`batch_sampler=`, which goes through `__getitems__`);
4. a sequential pass (validation order), where neighbouring moments share frames.

and prints moments/s (best of interleaved rounds), the ratio to the baseline, the CPU time per
moment (this process plus its workers: what the data costs, whatever else the machine runs;
2 cores / that = the rate two idle cores would give), and the bytes per frame on disk.
Run: python benchmarks/moments_bench.py [--frames 3000] [--batches 24] [--batch-size 64]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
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


def _cpu_of(pids: list[int]) -> float:
    """CPU seconds (user + system) used so far by processes `pids` (DataLoader workers)."""
    total = 0
    for pid in pids:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])  # utime, stime in clock ticks
    return total / os.sysconf("SC_CLK_TCK")


def timed(fn: Callable[[], int]) -> tuple[float, float]:
    """(moments/s, CPU us per moment) of fn in this process; fn returns the moments it made."""
    wall, cpu = time.perf_counter(), time.process_time()
    n = fn()
    return n / (time.perf_counter() - wall), (time.process_time() - cpu) / n * 1e6


def timed_loader(loader: torch.utils.data.DataLoader) -> tuple[float, float]:
    """One epoch after its first batch (workers start and prefetch first): rate, CPU us/moment.

    CPU counts this process and the workers, so CPU us/moment says what the data costs
    whatever else the machine was doing meanwhile.
    """
    it = iter(loader)
    pids = [w.pid for w in getattr(it, "_workers", [])]
    next(it)
    wall, cpu, n = time.perf_counter(), time.process_time() + _cpu_of(pids), 0
    for batch in it:
        n += len(batch["frame"])
    cpu = time.process_time() + _cpu_of(pids) - cpu
    return n / (time.perf_counter() - wall), cpu / n * 1e6


Method = Callable[[], tuple[float, float]]


def methods(path: Path, ds: MomentDataset, batches: list[list[int]], workers: int,
            batch_size: int, stats: dict[str, float]) -> dict[str, Method]:
    """Each method delivers the same moments (the loaders: whole epochs of the same sampler)."""
    moments = ds.frame_index[np.concatenate(batches)]
    quarter = batches[: max(1, len(batches) // 4)]
    loader = moment_loader(ds, batch_size, num_workers=workers, seed=1)
    pixels = moment_loader(MomentDataset([path], image_dtype="uint8"), batch_size,
                           num_workers=workers, seed=1)
    default = torch.utils.data.DataLoader(
        ds, batch_sampler=ModeBalancedBatchSampler(ds.behavioral, batch_size, seed=1),
        num_workers=workers, persistent_workers=True,
    )

    def sequential() -> int:
        val = MomentDataset([path])  # fresh readers: a pass in frame order from the start
        seq = np.arange(min(len(val), moments.size))
        for i in range(0, seq.size, batch_size):
            val.batch(seq[i : i + batch_size])
        stats["decodes"] = sum(r.decoded for r in val._readers.values()) / seq.size
        return seq.size

    return {
        "plain h5py read + JPEG decode loop (baseline)": lambda: timed(
            lambda: (plain_read(path, moments), moments.size)[1]),
        "Dataset.batch, 1 process": lambda: timed(
            lambda: sum(len(ds.batch(b)["frame"]) for b in batches)),
        "Dataset[i] one moment at a time, 1 process": lambda: timed(
            lambda: sum(1 for b in quarter for i in b if ds[i] is not None)),
        f"moment_loader (whole batches), {workers} workers": lambda: timed_loader(loader),
        f"moment_loader, uint8 images, {workers} workers": lambda: timed_loader(pixels),
        f"DataLoader(batch_sampler=) + collate, {workers} workers": lambda: timed_loader(default),
        "Dataset.batch in frame order (validation), 1 process": lambda: timed(sequential),
    }


def main() -> None:
    """Moments per second, Dataset against plain h5py, printed as a table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--batches", type=int, default=24)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3, help="interleaved repeats; best is shown")
    args = ap.parse_args()
    torch.set_num_threads(1)  # one process is one core; on 2 shared cores threads only contend

    with tempfile.TemporaryDirectory() as tmp:
        path = make_run(Path(tmp) / "bench.h5", args.frames)
        start = time.perf_counter()
        ds = MomentDataset([path])
        index_s = time.perf_counter() - start
        batches = list(ModeBalancedBatchSampler(ds.behavioral, args.batch_size, seed=1))
        stats: dict[str, float] = {}
        table = methods(path, ds, batches[: args.batches], args.workers, args.batch_size, stats)
        best = {name: (0.0, float("inf")) for name in table}
        for _ in range(args.rounds):  # interleaved, so a busy spell slows every method alike
            for name, fn in table.items():
                r, cpu = fn()
                best[name] = (max(best[name][0], r), min(best[name][1], cpu))

        base = next(iter(best.values()))[0]
        size = path.stat().st_size
        print(f"run: {args.frames} frames {HEIGHT}x{WIDTH} JPEG, {len(ds)} moments, index built "
              f"in {index_s * 1e3:.0f} ms; batch size {args.batch_size}; best of {args.rounds}")
        print(f"{'method':<56} {'moments/s':>9} {'x base':>7} {'CPU us/moment':>14}")
        for name, (r, cpu) in best.items():
            print(f"{name:<56} {r:>9.0f} {r / base:>7.2f} {cpu:>14.0f}")
        print(f"frame-order pass: {stats['decodes']:.2f} frames decoded a moment (4 without reuse)")
        print(f"bytes per frame on disk: {size / args.frames:.0f} a stereo pair, "
              f"{size / args.frames / 2:.0f} an image (raw: {HEIGHT * WIDTH * 3})")


if __name__ == "__main__":
    main()
