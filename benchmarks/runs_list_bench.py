"""The runs list at scale: GET /runs and the page's list render with 500 small runs.

Makes a temporary workspace of N small runs (60 frames of 94x168 JPEG each, modes, conditions,
sources, dates and a few autonomous runs varied), starts a real `multinet-view serve` on it and
measures, against a baseline workspace of N_BASE runs served the same way in the same run:

1. GET /api/v1/runs (whole list), cold (first request after start) and warm (median of 20);
2. GET /api/v1/runs with a filter, a search and a sort (median of 20);
3. thumbnails: the first and a repeated GET /runs/{name}/thumbnail (median over 50 runs);
   the health report, first and cached;
4. the page in Debian's Chromium: from navigation until the runs list holds every row
   (`[data-runs][data-loaded]` with N rows), median of 3 loads; and a filter typed in the search
   box until the list shows its answer.

Ratios (N runs / N_BASE runs) say how the cost grows with the workspace.
Run: python benchmarks/runs_list_bench.py [--runs 500] [--base 50] [--frames 60]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.integration.conftest import start_server, stop_server  # noqa: E402

CONDITIONS = ("day", "day-wet", "evening", "night", "night-wet", "day-mud")
SOURCES = ("multinet.sim", "donkeycar tub /data/tub", "rosbag /data/car.bag")
CHROMIUM = "/usr/bin/chromium"


def make_runs(folder: Path, n: int, frames: int) -> None:
    from multinet.runs import RunWriter

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:94, 0:168]
    for r in range(n):
        mode = r % 3
        autonomous = r % 10 == 9
        img = (((xx + 3 * r) % 256) // 2 + yy).astype(np.uint8)[..., None].repeat(3, axis=2)
        day = 1 + r % 28
        with RunWriter(folder / f"run-{r:04d}.h5", source=SOURCES[r % 3], jpeg_quality=60,
                       created=f"2019-{1 + r % 12:02d}-{day:02d}T10:00:00+00:00",
                       attrs={"condition": CONDITIONS[r % 6]}) as w:
            for i in range(frames):
                op = 0 if not autonomous else (2 if 20 <= i < 30 else 1)
                steer = float(np.clip(0.5 + 0.1 * rng.standard_normal(), 0, 1))
                mode_now = mode if i < frames // 2 else (mode + 1) % 3
                w.append(img, img, timestamp=i / 30, steer=steer, motor=0.6, behavioral=mode_now,
                         operation=op)


def median_ms(fn, repeats: int) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


def measure_api(url: str) -> dict[str, float]:
    with httpx.Client(base_url=f"{url}/api/v1", timeout=120) as c:
        t0 = time.perf_counter()
        runs = c.get("/runs").json()
        cold = (time.perf_counter() - t0) * 1000
        warm = median_ms(lambda: c.get("/runs").raise_for_status(), 20)
        query = {"mode": "follow", "condition": "night", "q": "sim", "sort": "created",
                 "order": "desc"}
        filtered = median_ms(lambda: c.get("/runs", params=query).raise_for_status(), 20)
        names = [r["name"] for r in runs][:50]
        first = []
        for name in names:
            t0 = time.perf_counter()
            c.get(f"/runs/{name}/thumbnail").raise_for_status()
            first.append((time.perf_counter() - t0) * 1000)
        again = median_ms(lambda: c.get(f"/runs/{names[0]}/thumbnail").raise_for_status(), 20)
        t0 = time.perf_counter()
        c.get("/health-report").raise_for_status()
        health_cold = (time.perf_counter() - t0) * 1000
        health_warm = median_ms(lambda: c.get("/health-report").raise_for_status(), 5)
    return {"runs": len(runs), "cold": cold, "warm": warm, "filtered": filtered,
            "thumb_first": statistics.median(first), "thumb_again": again,
            "health_cold": health_cold, "health_warm": health_warm}


def measure_page(url: str, n: int) -> dict[str, float]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                    args=["--headless", "--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        loads = []
        for _ in range(3):
            t0 = time.perf_counter()
            page.goto(url)
            page.wait_for_function(
                f"document.querySelectorAll('[data-runs] li[data-run]').length === {n}",
                timeout=120_000)
            loads.append((time.perf_counter() - t0) * 1000)
        page.wait_for_selector("body[data-ready='true']", timeout=120_000)
        t0 = time.perf_counter()
        page.fill("[data-run-filter] input[name='q']", "run-000")
        page.wait_for_function(
            "document.querySelectorAll('[data-runs] li[data-run]').length === 10")
        search = (time.perf_counter() - t0) * 1000
        browser.close()
    return {"page_load": statistics.median(loads), "search": search}


def bench(n: int, frames: int, root: Path) -> dict[str, float]:
    ws = root / f"ws{n}"
    t0 = time.perf_counter()
    make_runs(ws / "runs", n, frames)
    print(f"  made {n} runs in {time.perf_counter() - t0:.1f} s", flush=True)
    server = start_server(ws, "--no-rerun", "--no-viser", timeout=120)
    try:
        out = measure_api(server.url)
        out |= measure_page(server.url, n)
    finally:
        stop_server(server.proc)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--base", type=int, default=50)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        print(f"baseline: {args.base} runs", flush=True)
        base = bench(args.base, args.frames, Path(tmp))
        print(f"measured: {args.runs} runs", flush=True)
        big = bench(args.runs, args.frames, Path(tmp))
    rows = [("GET /runs, first after start", "cold"), ("GET /runs, warm (median)", "warm"),
            ("GET /runs filtered+searched+sorted", "filtered"),
            ("thumbnail, first (median of 50)", "thumb_first"),
            ("thumbnail, again (median)", "thumb_again"),
            ("GET /health-report, first", "health_cold"),
            ("GET /health-report, cached (median)", "health_warm"),
            ("page load until every row is listed", "page_load"),
            ("search typed until the list answers", "search")]
    print(f"\n{'':<40} {args.base:>6} runs {args.runs:>6} runs   ratio")
    for label, key in rows:
        print(f"{label:<40} {base[key]:>8.1f} ms {big[key]:>8.1f} ms {big[key] / base[key]:>6.2f}x")


if __name__ == "__main__":
    main()
