"""Names that become paths, and the job queue's limit: through a real server and the real CLI.

Every name a command turns into a file or folder (train, experiment, dagger, evaluate --drive
and import names) is refused the same way over HTTP (422 with the reason) and on the command
line (exit 2, one line); nothing is written outside the workspace; a NUL never reaches the
queue; and the queue refuses more than its limit of waiting jobs with 429.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import Server, start_server, stop_server, write_run

MAX_QUEUED = 3
LONG_TRAIN = {"epochs": 500, "batch_size": 8, "moments_per_epoch": 64, "threads": 1}
BAD_NAMES = [
    ("../../x", "one path component"),
    ("a/b", "one path component"),
    ("..", "not a name"),
    (".", "not a name"),
    ("x\x00y", "NUL"),
    ("a" * 65, "at most 64"),
    (".hidden", "must start with a letter or digit"),
    ("", "empty"),
    ("semi;colon", "may hold only"),
]


@pytest.fixture(scope="module")
def names_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("names") / "workspace"
    (root / "runs").mkdir(parents=True)
    write_run(root / "runs" / "a.h5", n=120)
    s = start_server(root, "--no-rerun", "--no-viser", "--max-queued-jobs", str(MAX_QUEUED))
    yield s
    stop_server(s.proc)


@pytest.fixture
def nc(names_server: Server) -> Iterator[httpx.Client]:
    with names_server.client() as c:
        yield c


def _outside(server: Server) -> set[str]:
    """Everything beside the workspace folder (where `../x` names would land)."""
    return {p.name for p in server.workspace.parent.iterdir() if not p.name.startswith("serve-")}


@pytest.mark.parametrize(("name", "reason"), BAD_NAMES)
@pytest.mark.parametrize(
    ("kind", "extra"),
    [("train", {}), ("experiment", {}), ("dagger", {}), ("evaluate", {"drive": True})],
)
def test_bad_names_are_422_with_the_reason(nc, names_server, kind, extra, name, reason):
    before, jobs = _outside(names_server), len(nc.get("/api/v1/jobs").json())
    r = nc.post("/api/v1/jobs", json={"kind": kind, "params": {**extra, "name": name}})
    assert r.status_code == 422, r.text
    assert reason in r.json()["detail"] and "name" in r.json()["detail"]
    assert len(r.text) < 400  # a 65-character name is not echoed whole, nor is anything big
    assert _outside(names_server) == before
    assert len(nc.get("/api/v1/jobs").json()) == jobs  # nothing was queued


def test_a_nul_anywhere_is_422_and_the_queue_goes_on(nc):
    for params in ({"paths": ["runs/a.h5\x00"]}, {"paths\x00": ["runs/a.h5"]}):
        r = nc.post("/api/v1/jobs", json={"kind": "validate", "params": params})
        assert r.status_code == 422 and "NUL" in r.json()["detail"], r.text
    job = nc.post("/api/v1/jobs", json={"kind": "validate", "params": {"paths": ["runs/a.h5"]}})
    assert job.status_code == 201, job.text
    deadline = time.monotonic() + 60
    while nc.get(f"/api/v1/jobs/{job.json()['id']}").json()["state"] not in ("succeeded", "failed"):
        assert time.monotonic() < deadline, "the queue stalled"
        time.sleep(0.1)
    assert nc.get(f"/api/v1/jobs/{job.json()['id']}").json()["state"] == "succeeded"


def test_only_job_commands_are_jobs(nc):
    for kind in ("serve", "drive", "import", "info"):
        r = nc.post("/api/v1/jobs", json={"kind": kind, "params": {}})
        assert r.status_code == 422, r.text


def test_a_good_name_is_accepted(nc):
    r = nc.post(
        "/api/v1/jobs", json={"kind": "train", "params": {**LONG_TRAIN, "name": "ok-1.b_c"}}
    )
    assert r.status_code == 201, r.text
    nc.post(f"/api/v1/jobs/{r.json()['id']}/cancel")


def test_the_queue_refuses_beyond_its_limit_with_429(nc):
    accepted, refused = [], None
    for i in range(MAX_QUEUED + 3):
        r = nc.post(
            "/api/v1/jobs", json={"kind": "train", "params": {**LONG_TRAIN, "name": f"q{i}"}}
        )
        if r.status_code == 429:
            refused = r
            break
        assert r.status_code == 201, r.text
        accepted.append(r.json()["id"])
    try:
        assert refused is not None, f"{len(accepted)} jobs accepted, none refused"
        assert f"the limit is {MAX_QUEUED}" in refused.json()["detail"]
        # the first may already run; the others wait: at most the limit waiting
        assert MAX_QUEUED <= len(accepted) <= MAX_QUEUED + 1
        assert nc.get("/api/v1/health").status_code == 200
    finally:
        for job_id in accepted:
            nc.post(f"/api/v1/jobs/{job_id}/cancel")
    r = nc.post("/api/v1/jobs", json={"kind": "train", "params": {**LONG_TRAIN, "name": "again"}})
    assert r.status_code == 201, r.text  # a cancelled job no longer counts
    nc.post(f"/api/v1/jobs/{r.json()['id']}/cancel")


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "viewer.cli", *args], capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize(
    "command",
    [
        ["train", "{ws}", "--name"],
        ["experiment", "{ws}", "--name"],
        ["dagger", "{ws}", "--name"],
        ["evaluate", "{ws}", "--drive", "--name"],
        ["import", "donkeycar", "{tub}", "--out", "{ws}", "--name"],
    ],
)
def test_the_cli_refuses_the_same_names_in_one_line(tmp_path: Path, command):
    ws = tmp_path / "ws"
    (ws / "runs").mkdir(parents=True)
    tub = Path(__file__).resolve().parents[1] / "fixtures" / "tub_v2"
    argv = [a.format(ws=ws, tub=tub) for a in command]
    for name, reason in (("../../x", "one path component"), ("..", "not a name")):
        done = _cli(*argv[:-1], f"{argv[-1]}={name}")
        assert done.returncode == 2, done.stderr
        assert done.stderr.count("\n") == 1 and reason in done.stderr, done.stderr
        assert "Traceback" not in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ws"]
    assert list((ws / "runs").iterdir()) == []
