"""Children die with the server, and a restarted server reconciles what its jobs left.

The attack (issue 25, item 5): after `kill -9` of the server, its training worker trained on and
saved a checkpoint while the restarted server listed the job as failed (and outside
`--max-training-jobs`); the int8 gate's worker and its resource tracker lived 20 minutes on.
Through real servers (`multinet-view serve` children) and real jobs.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import psutil
import pytest

from tests.integration.conftest import Server, make_workspace, start_server, stop_server
from tests.integration.test_jobs import start, wait_for
from tests.waiting import wait_until

LONG_TRAIN = {"epochs": 500, "batch_size": 8, "moments_per_epoch": 64, "threads": 1,
              "runs": ["expert"], "name": "long"}
GONE_WITHIN_S = 60.0  # generous: the machine is loaded


def _alive(pid: int) -> bool:
    """Running, sleeping or stopped; a zombie (its parent gone, not reaped yet) is not alive."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _kill_server(server: Server) -> None:
    """`kill -9` of the server process alone (not its group): it runs no cleanup at all."""
    os.kill(server.proc.pid, signal.SIGKILL)
    server.proc.wait(timeout=30)


def _gate_worker(server: Server) -> psutil.Process | None:
    """The int8 gate's pool worker: a spawned multiprocessing child of the server."""
    for child in psutil.Process(server.proc.pid).children():
        try:
            line = " ".join(child.cmdline())
        except psutil.NoSuchProcess:
            continue
        if "multiprocessing" in line and "resource_tracker" not in line:
            return child
    return None


@pytest.fixture
def ws(tmp_path: Path) -> Path:
    return make_workspace(tmp_path / "workspace")


def test_kill_9_of_the_server_ends_its_workers_and_the_restart_reconciles(ws: Path) -> None:
    server = start_server(ws, "--no-rerun", "--no-viser", int8=True)
    try:
        with server.client() as c:
            job = start(c, "train", LONG_TRAIN)
            running = wait_for(c, job["id"], ("running",), 120)
            worker = running["pid"]
            # a prediction starts the int8 gate's worker beside the training
            c.get("/api/v1/runs/expert/predictions", params={"model": "multinet_test"})
            gate = wait_until(lambda: _gate_worker(server), 120, "no int8 gate worker started")
            wait_until(lambda: wait_for(c, job["id"], ("running",))["progress"] > 0, 180,
                       "the training made no progress")
        family = {p.pid for p in psutil.Process(server.proc.pid).children(recursive=True)}
        assert worker in family and gate.pid in family, (worker, gate.pid, family)
        _kill_server(server)
        wait_until(lambda: not any(_alive(p) for p in family), GONE_WITHIN_S,
                   f"alive after the server's kill -9: {[p for p in family if _alive(p)]}")
    finally:
        stop_server(server.proc)

    again = start_server(ws, "--no-rerun", "--no-viser")
    try:
        with again.client() as c:
            old = c.get(f"/api/v1/jobs/{job['id']}").json()
            assert old["state"] == "failed", old
            assert "its worker is gone" in old["message"], old["message"]
            # the failed job does not hold the one training place: a new training runs at once
            new = start(c, "train", {**LONG_TRAIN, "name": "next"})
            assert wait_for(c, new["id"], ("running", "failed"), 120)["state"] == "running"
            c.post(f"/api/v1/jobs/{new['id']}/cancel")
            wait_for(c, new["id"], ("cancelled",), 60)
            models = c.get("/api/v1/models").json()
            names = [m["name"] for m in models]
            assert not [n for n in names if n.startswith(".") or "tmp" in n], names
            assert not [m for m in models if m.get("error")], models
    finally:
        stop_server(again.proc)


def test_a_worker_still_running_at_restart_is_stopped_and_said(ws: Path) -> None:
    """A worker frozen (SIGSTOP) so it cannot notice its server die: the next server ends it."""
    server = start_server(ws, "--no-rerun", "--no-viser")
    try:
        with server.client() as c:
            job = start(c, "train", LONG_TRAIN)
            worker = wait_for(c, job["id"], ("running",), 120)["pid"]
        os.killpg(worker, signal.SIGSTOP)
        _kill_server(server)
        time.sleep(2.0)
        assert _alive(worker)  # frozen, so still there
    finally:
        stop_server(server.proc)
    again = start_server(ws, "--no-rerun", "--no-viser")
    try:
        wait_until(lambda: not _alive(worker), GONE_WITHIN_S, "the old worker still runs")
        old = httpx.get(f"{again.url}/api/v1/jobs/{job['id']}", timeout=30).json()
        assert old["state"] == "failed"
        assert f"its worker (pid {worker}) still ran and was stopped" in old["message"], old
    finally:
        stop_server(again.proc)
        try:
            os.killpg(worker, signal.SIGKILL)
        except ProcessLookupError:
            pass
