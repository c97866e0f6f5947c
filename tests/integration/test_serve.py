"""`multinet-view serve` itself: a taken port is one clear line and exit 2, a missing workspace
too, and with no workspace the server copies sample_data/ to the user's data folder once."""

from __future__ import annotations

import filecmp
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.integration.conftest import start_server, stop_server, write_run
from viewer.workspace import default_workspace, sample_data_dir


def serve(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "viewer.cli", "serve", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, **(env or {})},
    )


@pytest.fixture
def taken_port():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    yield sock.getsockname()[1]
    sock.close()


@pytest.mark.parametrize("option", ["--port", "--viser-port"])
def test_taken_port_is_one_line_and_exit_2(tmp_path, taken_port, option):
    args = [str(tmp_path), "--port", "0", option, str(taken_port)]
    if option == "--port":
        args = [str(tmp_path), "--port", str(taken_port)]
    p = serve(*args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and f"port {taken_port}" in lines[0] and "in use" in lines[0], p.stderr
    assert "Traceback" not in p.stderr


def test_missing_workspace_is_one_line(tmp_path):
    p = serve(str(tmp_path / "nope"), "--port", "0")
    assert p.returncode == 2 and "no such workspace folder" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_default_workspace_is_a_copy_made_once(tmp_path):
    sample = tmp_path / "sample"
    write_run(sample / "runs" / "a.h5", n=10)
    data = tmp_path / "data"
    first = default_workspace(data, sample)
    assert first == data / "workspace"
    assert filecmp.cmp(first / "runs" / "a.h5", sample / "runs" / "a.h5", shallow=False)
    (first / "runs" / "a.labels.json").write_text("{}")  # the user's own change
    again = default_workspace(data, sample)
    assert again == first and (again / "runs" / "a.labels.json").exists()  # not copied over
    assert not (sample / "runs" / "a.labels.json").exists()  # the original is untouched
    assert [p.name for p in data.iterdir()] == ["workspace"]  # no partial copies left


@pytest.mark.slow
def test_serve_without_workspace_serves_the_sample_copy(tmp_path):
    if not any((sample_data_dir() / "runs").glob("*.h5")):
        pytest.skip("this checkout has no sample_data runs")
    before = sorted(p.name for p in (sample_data_dir() / "runs").iterdir())
    server = start_server_default(tmp_path)
    try:
        with server.client() as c:
            health = c.get("/api/v1/health").json()
            assert health["workspace"] == str(tmp_path / "multinet-view" / "workspace")
            names = {r["name"] for r in c.get("/api/v1/runs").json()}
        assert names == {Path(n).stem for n in before if n.endswith(".h5")}
    finally:
        stop_server(server.proc)
    assert sorted(p.name for p in (sample_data_dir() / "runs").iterdir()) == before


def start_server_default(data_home: Path):
    """`serve` with no workspace and XDG_DATA_HOME pointed at a temporary folder."""
    return start_server(
        Path(""),
        "--no-rerun",
        "--no-viser",
        env={"XDG_DATA_HOME": str(data_home)},
        workspace_arg=False,
        log_dir=data_home,
    )
