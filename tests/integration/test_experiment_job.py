"""An experiment job that cannot compare anything fails with exit 2 and one line in its log:
an empty validation split, an unknown route set (the CLI's own message, through the job queue)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.integration.conftest import Server, start_server, stop_server, write_run
from tests.integration.test_jobs import start, wait_for


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("experiment_jobs")
    for sub in ("runs", "models"):
        (root / sub).mkdir()
    write_run(root / "runs" / "a.h5", n=90)  # one 300-frame segment: no validation moments
    s = start_server(root, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


def _reason(server: Server, params: dict) -> str:
    with server.client() as c:
        job = start(c, "experiment", params)
        done = wait_for(c, job["id"], ("succeeded", "failed"), timeout=300)
        log = c.get(f"/api/v1/jobs/{job['id']}/log").text
    assert done["state"] == "failed" and done["exit_code"] == 2, done
    lines = [line for line in log.splitlines() if line.strip() and not line.startswith("$ ")]
    assert "Traceback" not in log and lines, log
    return lines[-1]


def test_an_empty_split_fails_the_job_with_one_line(server: Server) -> None:
    line = _reason(server, {"preset": "smoke", "name": "empty"})
    assert line.startswith("multinet-view experiment: no validation moments")
    assert not (Path(server.workspace) / "results" / "empty").exists()


def test_an_unknown_route_set_fails_the_job_with_one_line(server: Server) -> None:
    line = _reason(server, {"route_set": "moon", "val_fraction": 0.5, "segment_frames": 30})
    assert line.startswith("multinet-view experiment: unknown route set 'moon'")
