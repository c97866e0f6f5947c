"""Jobs over real HTTP: real `multinet-view` commands in child processes, with progress as
Server-Sent Events, logs, a queue of one training at a time, cancel, and crashes that leave
the server healthy."""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator

import httpx
import pytest

from tests.integration.conftest import Server, start_server, stop_server, write_model, write_run

LONG_TRAIN = {"epochs": 500, "batch_size": 8, "moments_per_epoch": 64, "name": "long", "threads": 1}


@pytest.fixture(scope="module")
def jobs_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A workspace of good runs only (training reads every run), and a server of its own."""
    root = tmp_path_factory.mktemp("jobs_workspace")
    for sub in ("runs", "models"):
        (root / sub).mkdir()
    write_run(root / "runs" / "a.h5", n=120)
    write_run(root / "runs" / "b.h5", n=120, autonomous=True)
    write_model(root / "models")
    s = start_server(root, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


@pytest.fixture
def jc(jobs_server: Server) -> Iterator[httpx.Client]:
    with jobs_server.client() as c:
        yield c


def wait_for(c: httpx.Client, job_id: str, states: tuple[str, ...], timeout: float = 120) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = c.get(f"/api/v1/jobs/{job_id}").json()
        if job["state"] in states:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} not {states} in {timeout} s: {job}")


def start(c: httpx.Client, kind: str, params: dict) -> dict:
    r = c.post("/api/v1/jobs", json={"kind": kind, "params": params})
    assert r.status_code == 201, r.text
    return r.json()


def test_validate_job_succeeds_with_its_log(jc):
    job = start(jc, "validate", {"paths": ["runs/a.h5"]})
    assert job["state"] in ("queued", "running") and job["kind"] == "validate"
    done = wait_for(jc, job["id"], ("succeeded", "failed"))
    assert done["state"] == "succeeded" and done["exit_code"] == 0 and done["progress"] == 1.0
    log = jc.get(f"/api/v1/jobs/{job['id']}/log")
    assert log.headers["content-type"].startswith("text/plain")
    assert "runs/a.h5: ok" in log.text
    assert job["id"] in {j["id"] for j in jc.get("/api/v1/jobs").json()}


def test_failing_job_is_failed_with_log_tail(jc, jobs_server):
    (jobs_server.workspace / "runs" / "bad.txt").write_text("x")
    job = start(jc, "validate", {"paths": ["runs/bad.txt"]})
    done = wait_for(jc, job["id"], ("succeeded", "failed"))
    assert done["state"] == "failed" and done["exit_code"] == 2
    assert "not an HDF5 file" in done["log_tail"]
    assert jc.get("/api/v1/health").status_code == 200


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        ({"kind": "teleport", "params": {}}, "kind"),
        ({"kind": "train", "params": {"warp": 9}}, "no option 'warp'"),
        ({"kind": "train", "params": {"epochs": "many"}}, "invalid int value"),
        ({"kind": "train", "params": {"kind": "gpt"}}, "invalid choice"),
        ({"kind": "train", "params": {"workspace": "/"}}, "set by the server"),
        ({"kind": "train", "params": {"fresh": "yes"}}, "switch"),
        ({"kind": "train", "params": {"epochs": [1, [2]]}}, "params"),
    ],
)
def test_bad_job_requests_are_422(jc, body, reason):
    r = jc.post("/api/v1/jobs", json=body)
    assert r.status_code == 422, r.text
    assert reason in r.text


def test_train_job_streams_progress_and_makes_a_model(jc):
    job = start(
        jc,
        "train",
        {
            "epochs": 2,
            "batch_size": 8,
            "moments_per_epoch": 16,
            "name": "tiny",
            "threads": 1,
            "fresh": True,
        },
    )
    events = []
    with jc.stream("GET", f"/api/v1/jobs/{job['id']}/events", timeout=180) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        kind = None
        for line in r.iter_lines():
            if line.startswith("event: "):
                kind = line[7:]
            elif line.startswith("data: "):
                events.append((kind, json.loads(line[6:])))
    assert events[-1][0] == "end"
    final = events[-1][1]
    assert final["state"] == "succeeded", jc.get(f"/api/v1/jobs/{job['id']}/log").text
    progress = [e["progress"] for k, e in events if k == "progress" and e["state"] == "running"]
    assert progress == sorted(progress)  # it only goes forward
    assert any(0 < p < 1 for p in progress)  # and it was seen in between, from the tqdm bar
    assert "models/tiny.safetensors" in final["result"]["files"]
    assert "tiny" in {m["name"] for m in jc.get("/api/v1/models").json()}


def test_queue_cancel_and_a_killed_job(jc):
    first = start(jc, "train", LONG_TRAIN)
    second = start(jc, "train", {**LONG_TRAIN, "name": "long2"})
    running = wait_for(jc, first["id"], ("running",))
    assert jc.get(f"/api/v1/jobs/{second['id']}").json()["state"] == "queued"  # one at a time
    # the server keeps answering while the job runs (how fast: benchmarks/server_bench.py)
    for _ in range(20):
        assert jc.get("/api/v1/runs/a/frames/3").status_code == 200
    # a queued job cancelled never starts
    cancelled = jc.post(f"/api/v1/jobs/{second['id']}/cancel").json()
    assert cancelled["state"] == "cancelled" and cancelled["pid"] is None
    assert jc.post(f"/api/v1/jobs/{second['id']}/cancel").status_code == 409
    # a job killed from outside is failed, with its log tail; the server is unaffected
    os.killpg(running["pid"], signal.SIGKILL)
    failed = wait_for(jc, first["id"], ("failed", "succeeded", "cancelled"))
    assert failed["state"] == "failed" and "signal 9" in failed["message"]
    assert failed["log_tail"] is not None
    assert jc.get("/api/v1/health").json()["status"] == "ok"
    # the queue moves on; cancel stops a running job's whole process group
    third = start(jc, "train", {**LONG_TRAIN, "name": "long3"})
    running = wait_for(jc, third["id"], ("running",))
    time.sleep(0.5)
    assert jc.post(f"/api/v1/jobs/{third['id']}/cancel").status_code == 200
    done = wait_for(jc, third["id"], ("cancelled", "failed", "succeeded"), timeout=30)
    assert done["state"] == "cancelled"
    with pytest.raises(ProcessLookupError):
        os.killpg(running["pid"], 0)


def test_unknown_job_is_404(jc):
    for path in ("/api/v1/jobs/nope", "/api/v1/jobs/nope/log", "/api/v1/jobs/nope/events"):
        assert jc.get(path).status_code == 404
    assert jc.post("/api/v1/jobs/nope/cancel").status_code == 404
