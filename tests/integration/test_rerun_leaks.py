"""Showing run after run in Rerun leaks nothing: over 100 run switches the server's memory stays
within 100 MB and its thread count flat (it took 105 MB per 30 switches, and kept a recording
stream and its batcher thread alive per run shown)."""

from __future__ import annotations

import time

import httpx
import psutil
import pytest

from tests.integration.conftest import Server

SWITCHES = 100
WARM_UP = 10  # imports, caches and the first exports settle first
MAX_GROWTH_MB = 100


def _show(client: httpx.Client, run: str, generation: int) -> int:
    r = client.post("/api/v1/views/select", json={"run": run, "frame": 5, "models": []})
    assert r.status_code == 200, r.text
    deadline = time.monotonic() + 60
    while (g := client.get("/api/v1/views").json()["rerun"]["generation"]) == generation:
        assert time.monotonic() < deadline, f"Rerun never showed {run}"
        time.sleep(0.02)
    return g


@pytest.mark.slow
def test_run_switches_leak_no_memory_and_no_threads(server: Server,
                                                    client: httpx.Client) -> None:
    deadline = time.monotonic() + 60
    while client.get("/api/v1/views").json()["rerun"]["reason"] == "starting":
        assert time.monotonic() < deadline
        time.sleep(0.1)
    proc = psutil.Process(server.proc.pid)
    generation = client.get("/api/v1/views").json()["rerun"]["generation"] or 0
    runs = ("expert", "drive")
    for i in range(WARM_UP):
        generation = _show(client, runs[i % 2], generation)
    rss0, threads0 = proc.memory_info().rss, proc.num_threads()
    for i in range(SWITCHES):
        generation = _show(client, runs[i % 2], generation)
    growth_mb = (proc.memory_info().rss - rss0) / 2**20
    threads = proc.num_threads()
    print(f"after {SWITCHES} switches: RSS +{growth_mb:.1f} MB, threads {threads0} -> {threads}")
    assert growth_mb < MAX_GROWTH_MB
    assert threads <= threads0 + 2, f"threads grew from {threads0} to {threads}"
    open_rrds = [f.path for f in proc.open_files() if f.path.endswith(".rrd")]
    assert len(open_rrds) <= 1, f"recordings left open: {open_rrds}"
