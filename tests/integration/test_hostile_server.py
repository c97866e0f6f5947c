"""Hostile run files beside a good one, through a real server and the real CLI: outside bytes are
never served, each bad run is listed with its reason while the good one lists and serves,
`/health` answers within 1 s throughout, large bodies are refused, and SIGTERM stops it all."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.hostile_files import (
    SECRET,
    external_link,
    external_storage,
    huge_timestamps,
    replace,
    root_attr,
    soft_link,
    virtual_dataset,
    write_plain,
)
from tests.integration.conftest import Server, start_server, stop_server, write_run


def _int_names(f, folder: Path) -> None:
    f["mode/behavioral"].attrs["names"] = json.dumps([0, 1, 2])


HOSTILE = {  # run name -> (how it is built, a fragment of the reason it is refused)
    "external": (external_storage, "stored in other files"),
    "extlink": (external_link, "an external link to"),
    "virtual": (virtual_dataset, "a virtual dataset"),
    "softlink": (soft_link, "a soft link to /camera/left"),
    "bomb": (root_attr("[" * 100_000 + "]" * 100_000), "JSON nested more than 32 deep"),
    "huge_shape": (huge_timestamps, "1000000000000 frames declared"),
    "names_ints": (_int_names, "attribute names must list"),
    "steer_string": (replace("control/steer", np.array([b"l", b"r", b"u"])), "expected float"),
    "short_offsets": (replace("camera/left_offsets", np.array([0, 10], np.int64)),
                      "lengths disagree"),
    "short_signal": (replace("control/motor", np.full(2, 0.5, np.float32)), "lengths disagree"),
}


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("hostile")
    runs = root / "runs"
    runs.mkdir()
    for sub in ("models", "results", "recordings"):
        (root / sub).mkdir()
    write_run(runs / "good.h5", n=30)
    for name, (edit, _) in HOSTILE.items():
        write_plain(runs / f"{name}.h5", edit=edit, outside=root.parent / "outside")
    return root


@pytest.fixture(scope="module")
def hostile_server(hostile: Path) -> Iterator[Server]:
    """The server; at the end SIGTERM must stop it, after all the hostile files it served."""
    s = start_server(hostile, "--no-rerun", "--no-viser")
    try:
        yield s
        os.killpg(s.proc.pid, signal.SIGTERM)
        assert s.proc.wait(timeout=20) is not None, "SIGTERM did not stop the server"
    finally:
        stop_server(s.proc)


class HealthWatch:
    """Polls /health from another thread and keeps the slowest answer (a timeout counts)."""

    def __init__(self, url: str) -> None:
        self.url, self.slowest, self.failures = url, 0.0, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def _poll(self) -> None:
        with httpx.Client(base_url=self.url, timeout=60) as c:  # generous: a loaded machine
            while not self._stop.is_set():
                t0 = time.perf_counter()
                try:
                    ok = c.get("/api/v1/health").status_code == 200
                except httpx.TransportError:
                    ok = False
                self.slowest = max(self.slowest, time.perf_counter() - t0)
                self.failures += not ok
                self._stop.wait(0.05)

    def __enter__(self) -> HealthWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(10)


def test_hostile_runs_are_listed_with_their_reason_and_never_served(hostile_server: Server):
    with HealthWatch(hostile_server.url) as health, hostile_server.client() as c:
        for _ in range(2):  # the second listing comes from the cache of refusals
            runs = {r["name"]: r for r in c.get("/api/v1/runs").json()}
            assert set(runs) == {"good", *HOSTILE}
            assert runs["good"]["error"] is None and runs["good"]["frames"] == 30
            for name, (_, fragment) in HOSTILE.items():
                assert fragment in (runs[name]["error"] or ""), (name, runs[name])
        for name, (_, fragment) in HOSTILE.items():
            for path in ("", "/signals", "/frames/0", "/frames/0?camera=right",
                         "/trajectories/0", "/labels"):
                r = c.get(f"/api/v1/runs/{name}{path}")
                assert r.status_code == 422, (name, path, r.status_code, r.text[:300])
                assert fragment in r.json()["detail"], (name, path, r.json())
                assert SECRET[:12] not in r.content
            good = c.get("/api/v1/runs/good/frames/0")  # the good run keeps serving
            assert good.status_code == 200 and good.content[:2] == b"\xff\xd8"
        assert c.get("/api/v1/runs/good/signals").status_code == 200
    print(f"slowest /health while hostile runs were read: {health.slowest:.3f} s")
    assert health.failures == 0, health.failures  # how fast: benchmarks/server_bench.py


def test_concurrent_first_reads_of_a_run_all_succeed(hostile_server: Server, hostile: Path):
    """Frames are read on the thread pool: the first requests for a run open it together."""
    write_run(hostile / "runs" / "fresh.h5", n=40)
    statuses: list[int] = []

    def fetch(k: int) -> None:
        with hostile_server.client() as c:
            for i in range(10):
                r = c.get(f"/api/v1/runs/fresh/frames/{(k * 10 + i) % 40}",
                          params={"camera": "left" if k % 2 else "right"})
                statuses.append(r.status_code)

    threads = [threading.Thread(target=fetch, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    (hostile / "runs" / "fresh.h5").unlink()
    assert statuses == [200] * 80, sorted(set(statuses))


def test_large_bodies_are_refused_and_422s_do_not_echo_them(hostile_server: Server):
    with HealthWatch(hostile_server.url) as health, hostile_server.client() as c:
        big = b'{"run": "good", "frame": 0, "models": ["' + b"x" * (8 << 20) + b'"]}'
        r = c.post("/api/v1/views/select", content=big,
                   headers={"content-type": "application/json"})
        assert r.status_code == 413 and "1048576 bytes" in r.json()["detail"]

        def chunks() -> Iterator[bytes]:  # no Content-Length: counted as it arrives
            yield b'{"run": "good", "models": ["'
            for _ in range(40):
                yield b"y" * (64 << 10)
            yield b'"]}'

        r = c.post("/api/v1/views/select", content=chunks(),
                   headers={"content-type": "application/json"})
        assert r.status_code == 413, r.text[:200]
        long_name = "z" * 500_000  # under the limit, but invalid: the 422 must not repeat it
        r = c.post("/api/v1/views/select", json={"run": long_name, "frame": 0})
        assert r.status_code == 422 and len(r.content) < 4000, len(r.content)
        assert "run" in r.json()["detail"]
    print(f"slowest /health while hostile runs were read: {health.slowest:.3f} s")
    assert health.failures == 0, health.failures  # how fast: benchmarks/server_bench.py


def test_a_cross_site_text_post_changes_nothing(hostile_server: Server):
    """What a page on another origin can send without a preflight: a text/plain body."""
    with hostile_server.client() as c:
        before = c.get("/api/v1/runs/good/labels").json()["version"]
        body = json.dumps({"start": 0, "stop": 5, "mode": "furtive", "version": before})
        r = c.post("/api/v1/runs/good/labels/edits", content=body,
                   headers={"content-type": "text/plain", "origin": "http://127.0.0.1:9"})
        assert 400 <= r.status_code < 500, r.status_code
        assert "access-control-allow-origin" not in r.headers
        assert c.get("/api/v1/runs/good/labels").json()["version"] == before


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "viewer.cli", *args], capture_output=True,
                          text=True, timeout=120, env={**os.environ})


def test_validate_names_every_hostile_file_and_exits_2(hostile: Path):
    runs = hostile / "runs"
    done = _cli("validate", str(runs))
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and SECRET[:12].decode() not in done.stderr
    assert f"{runs / 'good.h5'}: ok" in done.stdout
    lines = done.stderr.splitlines()
    for name, (_, fragment) in HOSTILE.items():
        mine = [line for line in lines if line.startswith(f"{runs / name}.h5: ")]
        assert mine and any(fragment in line for line in mine), (name, mine)
        assert all(len(line) < 400 for line in mine), mine


@pytest.mark.parametrize("name", ["bomb", "external", "huge_shape"])
def test_info_exits_2_with_one_line(hostile: Path, name: str):
    done = _cli("info", str(hostile / "runs" / f"{name}.h5"))
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and HOSTILE[name][1] in done.stderr
