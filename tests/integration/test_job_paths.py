"""Every path in a job's params stays in the workspace, `workspace` included; a job's result names
only its own files. Through a real server.

The attack (issue 25, item 4): an export job with `"workspace": "/elsewhere"` wrote
`recordings/*.rrd` outside, or copied an outside run in that `GET /recordings` then served, and
refused attempts still made `recordings/`, `results/` and `runs/` outside.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import Server, start_server, stop_server, write_run
from tests.integration.test_jobs import start, wait_for


@pytest.fixture(scope="module")
def paths_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    base = tmp_path_factory.mktemp("jobpaths")
    root = base / "workspace"
    (root / "runs").mkdir(parents=True)
    write_run(root / "runs" / "a.h5", n=60)
    outside = base / "elsewhere"  # a second workspace, with a run of its own
    (outside / "runs").mkdir(parents=True)
    write_run(outside / "runs" / "stranger.h5", n=30)
    s = start_server(root, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


@pytest.fixture
def pc(paths_server: Server) -> Iterator[httpx.Client]:
    with paths_server.client() as c:
        yield c


def _tree(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}


@pytest.mark.parametrize(("kind", "params"), [
    ("export", {"run": ["stranger"], "workspace": "{outside}"}),
    ("export", {"run": ["a"], "workspace": "{outside}"}),
    ("export", {"run": ["mcap", "a"], "workspace": "{outside}", "out": "x.mcap"}),
    ("export", {"run": ["a"], "workspace": "{empty}"}),
    ("export", {"run": ["a"], "workspace": "."}),
    ("train", {"workspace": "{outside}", "epochs": 1}),
    ("evaluate", {"workspace": "{outside}"}),
    ("experiment", {"workspace": "{outside}", "trials": 1}),
])
def test_a_workspace_param_is_refused_and_creates_nothing(
    pc: httpx.Client, paths_server: Server, kind: str, params: dict
) -> None:
    base = paths_server.workspace.parent
    outside, empty = base / "elsewhere", base / "not-yet"
    shutil.rmtree(empty, ignore_errors=True)
    filled = {k: (v.format(outside=outside, empty=empty) if isinstance(v, str) else v)
              for k, v in params.items()}
    before = _tree(outside)
    r = pc.post("/api/v1/jobs", json={"kind": kind, "params": filled})
    assert r.status_code == 422, r.text
    assert "workspace is set by the server" in r.json()["detail"]
    time.sleep(1.0)  # a job that had been queued would have started by now
    assert _tree(outside) == before
    assert not empty.exists()
    assert not pc.get("/api/v1/recordings").json()
    assert "stranger" not in {run["name"] for run in pc.get("/api/v1/runs").json()}


@pytest.mark.parametrize(("kind", "params", "reason"), [
    ("export", {"run": ["mcap", "a"], "out": "~/x.mcap"}, "without '..' or '~'"),
    ("export", {"run": ["~/stranger.h5"]}, "without '..' or '~'"),
    ("dagger", {"model": "/elsewhere/m.safetensors"}, "give a path relative"),
    ("dagger", {"model": "../../m.safetensors"}, "without '..'"),
    ("train", {"runs": ["../elsewhere/runs/stranger.h5"]}, "without '..'"),
])
def test_a_path_in_any_param_stays_inside(
    pc: httpx.Client, kind: str, params: dict, reason: str
) -> None:
    """Not only the options known to take paths: any value that looks like one."""
    r = pc.post("/api/v1/jobs", json={"kind": kind, "params": params})
    assert r.status_code == 422, r.text
    assert reason in r.json()["detail"]


def test_a_job_result_names_only_its_own_files(pc: httpx.Client, paths_server: Server) -> None:
    """A file another writer makes while an export runs is not in the export's result."""
    models = paths_server.workspace / "models"
    for attempt in range(3):
        job = start(pc, "export", {"run": ["a"], "out": f"recordings/a{attempt}.rrd"})
        wait_for(pc, job["id"], ("running", "succeeded", "failed"), 120)
        other = models / f"other{attempt}.safetensors"
        other.write_bytes(b"written by someone else")
        still_running = pc.get(f"/api/v1/jobs/{job['id']}").json()["state"] == "running"
        done = wait_for(pc, job["id"], ("succeeded", "failed"), 240)
        assert done["state"] == "succeeded", pc.get(f"/api/v1/jobs/{job['id']}/log").text
        files = done["result"]["files"]
        assert f"recordings/a{attempt}.rrd" in files, files
        assert f"models/{other.name}" not in files, files
        if still_running:
            return
    pytest.fail("the export finished before the other file was written, three times")
