"""What killed writes leave, and links that leave the workspace, through a real server.

On `serve` start the temporary files of killed writes are removed (only our own patterns, only
inside the workspace, never a link, never a file still being written, never a live drive's
.partial, which the live drive recovers). A checkpoint, labels sidecar or lock file that is a
link out of the workspace is not followed.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from multinet.labels import apply_edit, labels_path
from multinet.runs import Run
from tests.integration.conftest import Server, start_server, stop_server, write_model, write_run

WRITER = """
import sys, time
import numpy as np
from multinet.runs import RunWriter
w = RunWriter(sys.argv[1], source="killed")
img = np.zeros((94, 168, 3), np.uint8)
for i in range(5):
    w.append(img, img, timestamp=i / 30, steer=0.5, motor=0.5, behavioral=0, operation=0)
print("ready", flush=True)
time.sleep(120)
"""


@dataclass
class Setup:
    server: Server
    removed: list[Path]
    kept: list[Path]
    outside: Path


def _killed_writer(run: Path) -> Path:
    """A real RunWriter in a child process, killed with SIGKILL mid-run: its .partial stays."""
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(run)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partials = list(run.parent.glob(f".{run.name}.{proc.pid}.*.partial"))
    assert len(partials) == 1 and partials[0].stat().st_size > 0
    return partials[0]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Setup]:
    base = tmp_path_factory.mktemp("leftovers")
    ws, outside = base / "ws", base / "outside"
    for sub in ("runs/live", "models", "results", "recordings", "jobs"):
        (ws / sub).mkdir(parents=True)
    outside.mkdir()
    dead = _dead_pid()
    # what must go: a real killed writer's .partial, a dead writer's and an old .tmp
    removed = [_killed_writer(ws / "runs" / "imported.h5"),
               ws / "recordings" / f".r.rrd.{dead}.0123abcd.partial",
               ws / "models" / ".m.safetensors.k3j4h5g6.tmp"]
    for p in removed[1:]:
        p.write_bytes(b"x" * 1000)
    hour_ago = time.time() - 3600
    os.utime(removed[2], (hour_ago, hour_ago))
    # what must stay
    kept = [ws / "runs" / "live" / f".drive.h5.{dead}.89abcdef.partial",  # the live drive's
            ws / "runs" / f".writing.h5.{os.getpid()}.0123abcd.partial",  # its writer is alive
            ws / "models" / ".young.safetensors.abcdefgh.tmp",  # a write in progress
            ws / "runs" / "notes.partial", ws / "results" / "x.tmp"]  # not our patterns
    for p in kept:
        p.write_bytes(b"y")
    (outside / "target.partial").write_bytes(b"outside")
    link = ws / "runs" / f".link.h5.{dead}.fedcba98.partial"
    link.symlink_to(outside / "target.partial")
    kept.append(link)
    # links out: a checkpoint, a labels sidecar with real labels, a dangling lock
    write_model(ws / "models")
    write_model(outside, "elsewhere")
    (ws / "models" / "linked.safetensors").symlink_to(outside / "elsewhere.safetensors")
    for name in ("a", "b"):
        write_run(ws / "runs" / f"{name}.h5", n=30)
    with Run(ws / "runs" / "a.h5") as run:
        apply_edit(run, 0, 10, 2, version=0)
    sidecar = labels_path(ws / "runs" / "a.h5")
    shutil.move(sidecar, outside / "a.labels.json")
    sidecar.symlink_to(outside / "a.labels.json")
    lock = labels_path(ws / "runs" / "b.h5").with_suffix(".lock")
    lock.symlink_to(outside / "created-by-the-lock")
    server = start_server(ws, "--no-rerun", "--no-viser")
    yield Setup(server, removed, kept, outside)
    stop_server(server.proc)


@pytest.fixture
def c(setup: Setup) -> Iterator[httpx.Client]:
    with setup.server.client() as client:
        yield client


def test_serve_removes_the_leftovers_of_killed_writes(setup: Setup):
    for p in setup.removed:
        assert not p.exists() and not p.is_symlink(), p
    for p in setup.kept:
        assert p.is_symlink() or p.exists(), p
    assert (setup.outside / "target.partial").read_bytes() == b"outside"
    assert "removed 3 leftover temporary file(s)" in setup.server.output()


def test_a_checkpoint_linked_out_is_not_listed(c):
    names = {m["name"] for m in c.get("/api/v1/models").json()}
    assert "multinet_test" in names and "linked" not in names


def test_a_labels_sidecar_linked_out_is_not_read(c, setup: Setup):
    r = c.get("/api/v1/runs/a/labels")
    assert r.status_code == 422 and "symbolic link" in r.json()["detail"], r.text
    edit = {"start": 0, "stop": 5, "mode": "follow", "version": 1}
    assert c.post("/api/v1/runs/a/labels/edits", json=edit).status_code == 422
    assert (setup.outside / "a.labels.json").is_file()  # untouched


def test_a_lock_file_linked_out_is_not_followed(c, setup: Setup):
    edit = {"start": 0, "stop": 5, "mode": "follow", "version": 0}
    r = c.post("/api/v1/runs/b/labels/edits", json=edit)
    assert r.status_code == 422 and "symbolic link" in r.json()["detail"], r.text
    assert not (setup.outside / "created-by-the-lock").exists()
    assert c.get("/api/v1/health").status_code == 200
