"""Named pipes and oversized sidecars in a workspace: listed with their reason, never waited on.

Issue 25: `runs/<run>.labels.json` as a FIFO (tar archives carry them) hung `GET /runs`; about
40 such requests took every worker thread and `/health` stopped answering. A 56 MB sidecar of
600,000 edits took 24.6 s to load and stalled `/health` past 1 s. Both are here at once, in a
workspace served by a real server, beside FIFOs among the models, results and recordings.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from multinet.labels import MAX_SIDECAR_BYTES
from multinet.runs import Run
from tests.integration.conftest import N_FRAMES, Server, make_workspace, start_server, stop_server
from tests.integration.test_hostile_server import HealthWatch

BIG_EDITS = 600_000  # the sidecar: 56 MB


def _big_sidecar(run: Path) -> Path:
    """A well-formed sidecar of the run with 600,000 edits, as a hand or a script could make."""
    with Run(run) as r:
        run_id = r.run_id
    at = "2026-12-22T12:00:00.000000+00:00"
    edits = [{"start": i % (N_FRAMES - 1), "stop": i % (N_FRAMES - 1) + 1, "mode": i % 3,
              "made_on": i, "at": at} for i in range(BIG_EDITS)]
    path = run.with_name(run.stem + ".labels.json")
    path.write_text(json.dumps({"format": "multinet-labels", "format_version": 1,
                                "run_id": run_id, "n_frames": N_FRAMES, "version": BIG_EDITS,
                                "edits": edits}))
    return path


@pytest.fixture(scope="module")
def special(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = make_workspace(tmp_path_factory.mktemp("special") / "ws")
    os.mkfifo(root / "runs" / "expert.labels.json")
    os.mkfifo(root / "runs" / "pipe.h5")
    os.mkfifo(root / "models" / "pipe.safetensors")
    os.mkfifo(root / "results" / "exp1" / "pipe.json")
    os.mkfifo(root / "recordings" / "pipe.rrd")
    big = _big_sidecar(root / "runs" / "drive.h5")
    assert big.stat().st_size > 50 << 20
    return root


@pytest.fixture(scope="module")
def server(special: Path) -> Iterator[Server]:
    s = start_server(special, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


def _listed(server: Server) -> dict[str, dict]:
    with server.client() as c:
        r = c.get("/api/v1/runs")
    assert r.status_code == 200, r.text
    body = r.json()
    return {run["name"]: run for run in body}


def test_a_fifo_sidecar_lists_its_run_with_the_reason(server: Server) -> None:
    with HealthWatch(server.url) as health:
        runs = _listed(server)
        with server.client() as c:
            r = c.get("/api/v1/runs/expert/labels")
    assert "named pipe (FIFO)" in runs["expert"]["error"], runs["expert"]
    assert "expert.labels.json" in runs["expert"]["error"]
    assert runs["raw"].get("error") in (None, ""), runs["raw"]  # the other runs list as usual
    assert "pipe" not in runs  # a FIFO is not a run file
    assert r.status_code == 422 and "named pipe" in r.json()["detail"], r.text
    assert health.failures == 0


def test_40_concurrent_requests_at_a_fifo_leave_health_answering(server: Server) -> None:
    def one(k: int) -> int:
        with httpx.Client(base_url=server.url, timeout=60) as c:
            route = "/api/v1/runs/expert/labels" if k % 2 else "/api/v1/runs"
            return c.get(route).status_code

    with HealthWatch(server.url) as health, ThreadPoolExecutor(40) as pool:
        codes = list(pool.map(one, range(40)))
    assert sorted(set(codes)) == [200, 422], codes
    assert health.failures == 0, health.failures
    with server.client() as c:
        assert c.get("/api/v1/health").status_code == 200


def test_other_fifos_are_never_opened(server: Server) -> None:
    with server.client() as c:
        models = c.get("/api/v1/models")
        result = c.get("/api/v1/results/exp1/pipe.json")
        recording = c.get("/api/v1/recordings/pipe.rrd")
        run = c.get("/api/v1/runs/pipe/labels")
    assert models.status_code == 200, models.text
    assert result.status_code == 404 and recording.status_code == 404 and run.status_code == 404


def test_a_sidecar_over_the_limit_is_refused_by_its_size(server: Server) -> None:
    runs = _listed(server)
    with server.client() as c:
        r = c.get("/api/v1/runs/drive/labels")
    limit = f"over {MAX_SIDECAR_BYTES >> 20} MiB"
    assert limit in runs["drive"]["error"], runs["drive"]
    assert r.status_code == 422 and limit in r.json()["detail"], r.text


def test_health_answers_while_the_large_sidecar_is_asked_for(server: Server) -> None:
    """Four clients ask for the 56 MB sidecar over and over (before: 24.6 s each, holding the
    interpreter); /health, polled every 50 ms meanwhile, answers every time. How fast it
    answers is a speed, measured by benchmarks/refusal_bench.py (the sidecar's refusal against
    a good sidecar's read): a speed assert fails on a loaded machine and proves nothing."""
    stop = time.monotonic() + 8
    asked: list[float] = []

    def ask(_: int) -> int:
        n = 0
        with httpx.Client(base_url=server.url, timeout=60) as c:
            while time.monotonic() < stop:
                t0 = time.perf_counter()
                assert c.get("/api/v1/runs/drive/labels").status_code == 422
                asked.append(time.perf_counter() - t0)
                n += 1
        return n

    with HealthWatch(server.url) as health, ThreadPoolExecutor(4) as pool:
        done = sum(pool.map(ask, range(4)))
    print(f"/health slowest {health.slowest * 1000:.0f} ms while {done} requests for the "
          f"56 MB sidecar ran (slowest {max(asked) * 1000:.0f} ms)")
    assert done >= 4  # each client was refused at least once while /health was polled
    assert health.failures == 0, health.failures
