"""A real server for the integration tests: `multinet-view serve` in a child process on a free
127.0.0.1 port, over a workspace of real run files and a real (untrained) checkpoint.

One server serves the whole session (starting one costs a few seconds of imports); tests that
change state use their own runs or undo what they did.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest

from multinet.runs import RunWriter

N_FRAMES = 90


def frame_image(i: int, camera: int, height: int = 94, width: int = 168) -> np.ndarray:
    """Flat colours that encode (frame, camera) and survive JPEG (within a few levels)."""
    img = np.empty((height, width, 3), np.uint8)
    img[..., 0] = (i * 7) % 256
    img[..., 1] = 60 + 120 * camera
    img[..., 2] = (i * 3 + 40) % 256
    return img


def write_run(
    path: Path, n: int = N_FRAMES, *, encoding: str = "jpeg", autonomous: bool = False
) -> Path:
    """A run: behavioral direct / follow / furtive in thirds; with `autonomous`, the network
    drives with two corrections (frames 20-29 and 60-64)."""
    behavioral = np.repeat([0, 1, 2], -(-n // 3))[:n]
    operation = np.zeros(n, int)
    if autonomous:
        operation[:] = 1
        operation[20:30] = 2
        operation[60:65] = 2
    with RunWriter(path, encoding=encoding, source="test") as w:
        for i in range(n):
            w.append(
                frame_image(i, 0),
                frame_image(i, 1),
                timestamp=i / 30.0,
                steer=0.5 + 0.3 * np.sin(i / 10),
                motor=0.6,
                behavioral=int(behavioral[i]),
                operation=int(operation[i]),
            )
    return path


def write_model(folder: Path, name: str = "multinet_test", kind: str = "multinet") -> None:
    """A real checkpoint of an untrained network (seeded, so its predictions are repeatable)."""
    import torch

    from multinet.checkpoints import save_checkpoint
    from multinet.nets import NetConfig, build_net

    modes = ["direct", "follow", "furtive"]
    torch.manual_seed(0)
    if kind == "mtl":
        for mode in modes:
            net = build_net(NetConfig(kind="mtl"))
            save_checkpoint(
                folder / f"{name}-{mode}.safetensors",
                net,
                {
                    "kind": "mtl",
                    "group": name,
                    "mode": mode,
                    "modes": modes,
                    "epoch": 1,
                    "metrics": {"val_loss": 0.5},
                },
            )
    else:
        net = build_net(NetConfig(kind="multinet"))
        save_checkpoint(
            folder / f"{name}.safetensors",
            net,
            {"kind": "multinet", "modes": modes, "epoch": 3, "metrics": {"val_loss": 0.25}},
        )


def make_workspace(root: Path) -> Path:
    for sub in ("runs", "models", "results/exp1", "recordings"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    write_run(root / "runs" / "expert.h5")
    write_run(root / "runs" / "drive.h5", autonomous=True)
    write_run(root / "runs" / "raw.h5", n=30, encoding="raw")
    (root / "runs" / "dagger").mkdir()
    write_run(root / "runs" / "dagger" / "r1.h5", n=20)
    (root / "runs" / "broken.h5").write_bytes(b"not an hdf5 file")
    write_model(root / "models")
    write_model(root / "models", "mtl_test", kind="mtl")
    (root / "results" / "exp1" / "summary.json").write_text(
        json.dumps({"delta_loss_percent": 12.5})
    )
    (root / "results" / "exp1" / "losses.csv").write_text("mode,loss\ndirect,0.1\n")
    (root / "secret.txt").write_text("outside the served folders")
    return root


@dataclass
class Server:
    url: str
    workspace: Path
    proc: subprocess.Popen
    log: Path

    def output(self) -> str:
        return self.log.read_text()

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30, **kw)


def start_server(
    workspace: Path,
    *extra: str,
    env: dict | None = None,
    timeout: float = 60,
    workspace_arg: bool = True,
    log_dir: Path | None = None,
    int8: bool = False,
) -> Server:
    """`multinet-view serve WORKSPACE --port 0` in a child process; waits until it answers.

    Its output goes to `WORKSPACE/../serve-<n>.log` (a file, not a pipe nobody reads, which
    would block the server once full). Without `int8` the server predicts in fp32
    (`--no-int8`): each model's int8 gate costs about 23 s of CPU in the background, which
    every server of the suite would pay on two cores; the tests of the int8 path ask for it.
    """
    if not int8 and "--no-int8" not in extra:
        extra = (*extra, "--no-int8")
    where = [str(workspace)] if workspace_arg else []
    cmd = [sys.executable, "-m", "viewer.cli", "serve", *where, "--port", "0", *extra]
    log_path = (log_dir or workspace.parent) / f"serve-{os.getpid()}-{time.monotonic_ns()}.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            cmd,
            stdout=log,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, **(env or {})},
            start_new_session=True,
        )
    deadline = time.monotonic() + timeout
    url = None
    while time.monotonic() < deadline and proc.poll() is None:
        if url is None:
            match = re.search(r"at (http://127\.0\.0\.1:\d+)/", log_path.read_text())
            url = match.group(1) if match else None
        if url is not None:
            try:
                if httpx.get(f"{url}/api/v1/health", timeout=2).status_code == 200:
                    return Server(url, workspace, proc, log_path)
            except httpx.TransportError:
                pass
        time.sleep(0.1)
    stop_server(proc)
    raise RuntimeError(f"server did not start: {log_path.read_text()[-2000:]}")


def stop_server(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="session")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_workspace(tmp_path_factory.mktemp("workspace"))


@pytest.fixture(scope="session")
def server(workspace: Path) -> Iterator[Server]:
    s = start_server(workspace)
    yield s
    stop_server(s.proc)


@pytest.fixture
def client(server: Server) -> Iterator[httpx.Client]:
    with server.client() as c:
        yield c
