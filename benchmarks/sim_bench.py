"""Simulator speed: render a stereo pair + step the car, per frame; alone, on 2 processes, and
with the run writer's JPEG encode. Prints frames/s and ratios against baselines measured here:
the real-time rate (30 frames/s) and a plain expert step without rendering.

    python benchmarks/sim_bench.py [--frames N] [--workers 2]

Goal (issue 3): >= 1,000 frames/s on 2 cores, an hour of driving (108,000 frames) in < 2 min.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from multinet.modes import BehavioralMode
from multinet.runs import encode_jpeg
from multinet.sim import World
from multinet.sim.drive import Episode
from multinet.sim.render import Renderer
from multinet.trajectory import CarParams


def _episode(seed: int) -> tuple[Episode, Renderer]:
    world = World.generate(seed, "day")
    ep = Episode(world, BehavioralMode.FOLLOW, seed=seed, start_s=10.0, car=CarParams())
    return ep, Renderer(world)


def frames_per_second(
    frames: int, seed: int = 0, render: bool = True, jpeg: bool = False, clock: str = "perf_counter"
) -> float:
    """Frames/s of one process: expert command + vehicle step (+ stereo render, + JPEG).

    clock "process_time" counts this process's CPU seconds instead of wall seconds: on a
    machine shared with other work it estimates what one uncontended core does.
    """
    timer = getattr(time, clock)
    ep, renderer = _episode(seed)
    start = timer()
    for _ in range(frames):
        if render:
            left, right = renderer.render(ep.vehicle.pose, ep.lead.pose if ep.lead else None)
            if jpeg:
                encode_jpeg(left, 60), encode_jpeg(right, 60)
        steer, motor = ep.expert.command(ep.vehicle, ep.lead)
        ep.advance(steer, motor)
    return frames / (timer() - start)


def render_only(frames: int, seed: int = 0, clock: str = "perf_counter", repeats: int = 1) -> float:
    """Frames/s of the renderer alone, on poses recorded beforehand (best of `repeats`)."""
    timer = getattr(time, clock)
    ep, renderer = _episode(seed)
    poses = []
    for _ in range(frames):
        poses.append((ep.vehicle.pose, ep.lead.pose))
        ep.advance(*ep.expert.command(ep.vehicle, ep.lead))
    best = float("inf")
    for _ in range(repeats):
        start = timer()
        for pose, lead in poses:
            renderer.render(pose, lead)
        best = min(best, timer() - start)
    return frames / best


def parallel(frames: int, workers: int) -> float:
    """Frames/s of `workers` processes, each driving its own world (how an hour is made)."""
    with ProcessPoolExecutor(workers) as pool:
        list(pool.map(frames_per_second, [50] * workers, range(workers)))  # warm up
        start = time.perf_counter()
        list(pool.map(frames_per_second, [frames] * workers, range(workers)))
        return workers * frames / (time.perf_counter() - start)


def main() -> None:
    """Simulator frames/s."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=3000)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    n = args.frames
    step = frames_per_second(n, render=False)
    rend = render_only(n)
    one = frames_per_second(n)
    with_jpeg = frames_per_second(n, jpeg=True)
    many = parallel(n, args.workers)
    cpu = frames_per_second(n, clock="process_time")
    render_cpu = render_only(min(n, 1000), clock="process_time", repeats=3)
    print(f"expert step only (baseline)  {step:8.0f} frames/s")
    print(f"stereo render only           {rend:8.0f} frames/s")
    print(f"render + step, 1 process     {one:8.0f} frames/s  {one / 30:6.1f}x real time")
    print(
        f"  + JPEG q60 both cameras    {with_jpeg:8.0f} frames/s  {with_jpeg / 30:6.1f}x real time"
    )
    print(
        f"render + step, {args.workers} processes   {many:8.0f} frames/s  "
        f"{many / 30:6.1f}x real time"
        f"  {many / one:4.2f}x one process"
    )
    print(
        f"render + step per CPU second {cpu:8.0f} frames/s  (x{args.workers} cores: "
        f"{cpu * args.workers:.0f} frames/s if uncontended)"
    )
    print(
        f"stereo render CPU time       {1e6 / render_cpu:8.0f} us  (x{args.workers} cores: "
        f"{render_cpu * args.workers:.0f} renders/s; best of 3, process_time)"
    )
    print(f"an hour of driving (108,000 frames) on {args.workers} processes: {108000 / many:.0f} s")
    print(
        f"render cost vs step cost: {step / one:.1f}x; load average at the end: "
        f"{np.round(__import__('os').getloadavg(), 1).tolist()}"
    )


if __name__ == "__main__":
    main()
