"""The server under load: frame latency with concurrent clients, and whole-run predictions.

Starts a real `multinet-view serve` (child process, 127.0.0.1, free port) on a temporary
workspace with one long run (10,000 frames by default, JPEG) and an untrained MultiNet
checkpoint, then measures:

1. frame endpoint latency, p50 / p99, with 16 concurrent keep-alive clients on loopback
   (goal: p99 <= 20 ms), against a baseline of the same load on /api/v1/health (the cost of
   HTTP and the framework alone), and the in-process `Run.jpeg` read that the endpoint does;
2. predictions for the whole run through the API (first request -> 200 ready; goal <= 30 s),
   against a baseline of the network's forward passes alone on random input of the same shape,
   in this process.

The client is a minimal asyncio HTTP/1.1 client, so its own overhead stays well under the
server's. On a shared 2-core machine the numbers are noisy: run it on a quiet machine.
Run: python benchmarks/server_bench.py [--frames 10000] [--requests 4000] [--clients 16]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

HEIGHT, WIDTH = 94, 168


def make_run(path: Path, n: int) -> None:
    """A run of n frames with a drifting gradient and some texture (JPEG like real frames)."""
    from multinet.runs import RunWriter

    rng = np.random.default_rng(0)
    texture = rng.integers(0, 24, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    with RunWriter(path, encoding="jpeg", jpeg_quality=60, source="bench") as w:
        for i in range(n):
            base = ((xx + i) % 256)[..., None] // 2 + (yy * 2)[..., None]
            img = (base + texture).astype(np.uint8)  # (94, 168, 3)
            w.append(img, img[:, ::-1].copy(), timestamp=i / 30.0,
                     steer=0.5 + 0.3 * np.sin(i / 50), motor=0.6, behavioral=(i // 500) % 3)


def make_model(folder: Path) -> None:
    import torch

    from multinet.checkpoints import save_checkpoint
    from multinet.nets import NetConfig, build_net

    torch.manual_seed(0)
    save_checkpoint(folder / "bench.safetensors", build_net(NetConfig()),
                    {"kind": "multinet", "modes": ["direct", "follow", "furtive"], "epoch": 0})


def start_server(workspace: Path) -> tuple[subprocess.Popen, str]:
    cmd = [sys.executable, "-m", "viewer.cli", "serve", str(workspace), "--port", "0",
           "--no-rerun", "--no-viser"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, start_new_session=True)
    line = proc.stdout.readline()  # type: ignore[union-attr]
    match = re.search(r"at (http://127\.0\.0\.1:\d+)/", line)
    if not match:
        proc.kill()
        raise SystemExit(f"server did not start: {line}")
    url = match.group(1)
    for _ in range(300):
        try:
            if httpx.get(f"{url}/api/v1/health").status_code == 200:
                return proc, url
        except httpx.TransportError:
            time.sleep(0.1)
    raise SystemExit("server did not answer")


async def _client(host: str, port: int, paths: list[str], out: list[float]) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    try:
        for path in paths:
            t0 = time.perf_counter()
            writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
            head = await reader.readuntil(b"\r\n\r\n")
            status = int(head.split(b" ", 2)[1])
            length = int(re.search(rb"content-length: (\d+)", head, re.I).group(1))  # type: ignore[union-attr]
            await reader.readexactly(length)
            out.append(time.perf_counter() - t0)
            if status != 200:
                raise RuntimeError(f"{path}: HTTP {status}")
    finally:
        writer.close()


def load(url: str, paths: list[str], clients: int) -> tuple[np.ndarray, float]:
    """Latencies (s) of `paths` spread over `clients` concurrent connections, and wall time."""
    host, port = url.removeprefix("http://").split(":")
    out: list[float] = []
    shares = [paths[i::clients] for i in range(clients)]

    async def main() -> None:
        await asyncio.gather(*(_client(host, int(port), s, out) for s in shares))

    t0 = time.perf_counter()
    asyncio.run(main())
    return np.array(out), time.perf_counter() - t0


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc), to price a request in CPU."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


SERVER_PID = 0


def measured(url: str, paths: list[str], clients: int) -> tuple[np.ndarray, float, float]:
    """Latencies, wall time, and the server's CPU milliseconds per request.

    CPU per request does not depend on what else the machine runs: on an idle core, 16
    concurrent clients would wait about 16 x that in the queue (p50), which is what the
    latency goal really asks of the server on a quiet machine.
    """
    c0 = cpu_seconds(SERVER_PID)
    lat, wall = load(url, paths, clients)
    return lat, wall, (cpu_seconds(SERVER_PID) - c0) / len(paths) * 1e3


def report(name: str, lat: np.ndarray, wall: float, cpu_ms: float) -> tuple[float, float, float]:
    p50, p99 = np.percentile(lat, 50) * 1e3, np.percentile(lat, 99) * 1e3
    print(f"  {name:<28} p50 {p50:6.2f} ms   p99 {p99:6.2f} ms   {len(lat) / wall:7.0f} req/s"
          f"   server CPU {cpu_ms:.3f} ms/request")
    return p50, p99, cpu_ms


def bench_frames(url: str, run: Path, n: int, requests: int, clients: int) -> None:
    from multinet.runs import Run

    rng = random.Random(0)
    frames = [f"/api/v1/runs/long/frames/{rng.randrange(n)}?camera={rng.choice(['left', 'right'])}"
              for _ in range(requests)]
    load(url, frames[:200], clients)  # warm up: open the run, fill the page cache
    print(f"frame endpoint, {clients} concurrent clients, {requests} requests:")
    h50, h99, hcpu = report("baseline: /api/v1/health",
                            *measured(url, ["/api/v1/health"] * requests, clients))
    f50, f99, fcpu = report("frames", *measured(url, frames, clients))
    with Run(run) as r:
        idx = [rng.randrange(n) for _ in range(2000)]
        t0 = time.perf_counter()
        for i in idx:
            r.jpeg(i, "left")
        read_us = (time.perf_counter() - t0) / len(idx) * 1e6
    print(f"  in-process Run.jpeg read: {read_us:.0f} us a frame")
    print(f"  ratio frames / health: p50 {f50 / h50:.2f}x, p99 {f99 / h99:.2f}x, "
          f"CPU {fcpu / hcpu:.2f}x;  goal p99 <= 20 ms: {'met' if f99 <= 20 else 'NOT met'} "
          f"({f99:.1f} ms; {clients} x CPU per request = {clients * fcpu:.1f} ms on an idle core)")


def bench_predictions(url: str, n: int, batch: int) -> None:
    import torch

    from multinet.checkpoints import list_models, load_predictor

    print(f"predictions for a whole {n}-frame run through the API:")
    c0, t0 = cpu_seconds(SERVER_PID), time.perf_counter()
    with httpx.Client(base_url=url, timeout=60) as c:
        while True:
            r = c.get("/api/v1/runs/long/predictions", params={"model": "bench"})
            if r.status_code == 200:
                break
            if r.status_code != 202:
                raise SystemExit(f"predictions failed: {r.status_code} {r.text}")
            time.sleep(0.2)
        api_s = time.perf_counter() - t0
        api_cpu = cpu_seconds(SERVER_PID) - c0
        rows = len(r.json()["values"])
    # baseline: the same forward passes on random input, in this process
    info = list_models(Path(WORKSPACE) / "models")[0]
    predictor = load_predictor(info)
    x = torch.rand(batch, 12, HEIGHT, WIDTH) - 0.5  # (B, 12, 94, 168)
    modes = torch.zeros(batch, dtype=torch.int64)
    predictor(x, modes)
    batches = -(-n // batch)
    sampled = min(batches, 20)  # timed on up to 20 batches, scaled to the run
    t1 = time.perf_counter()
    for _ in range(sampled):
        predictor(x, modes)  # (B, 20)
    net_s = (time.perf_counter() - t1) * batches / sampled
    print(f"  API, first request to 200 with {rows} rows: {api_s:.1f} s "
          f"({n / api_s:.0f} moments/s); goal <= 30 s: {'met' if api_s <= 30 else 'NOT met'}")
    print(f"  server CPU time for it: {api_cpu:.1f} s (over {os.cpu_count()} cores: "
          f"{api_cpu / (os.cpu_count() or 1):.1f} s of wall time on an idle machine)")
    print(f"  baseline, network forward passes only (batch {batch}, this process): {net_s:.1f} s")
    print(f"  ratio API / network alone: {api_s / net_s:.2f}x")


WORKSPACE = ""


def main() -> None:
    global WORKSPACE, SERVER_PID
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=10_000)
    p.add_argument("--requests", type=int, default=4000)
    p.add_argument("--clients", type=int, default=16)
    p.add_argument("--batch", type=int, default=64, help="the server's predict batch (default)")
    p.add_argument("--skip-predictions", action="store_true")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="server_bench_") as tmp:
        WORKSPACE = tmp
        root = Path(tmp)
        for sub in ("runs", "models"):
            (root / sub).mkdir()
        t0 = time.perf_counter()
        make_run(root / "runs" / "long.h5", args.frames)
        make_model(root / "models")
        print(f"made a {args.frames}-frame run in {time.perf_counter() - t0:.1f} s; "
              f"{os.cpu_count()} CPUs")
        proc, url = start_server(root)
        SERVER_PID = proc.pid
        try:
            bench_frames(url, root / "runs" / "long.h5", args.frames, args.requests, args.clients)
            if not args.skip_predictions:
                bench_predictions(url, args.frames, args.batch)
        finally:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=20)


if __name__ == "__main__":
    main()
