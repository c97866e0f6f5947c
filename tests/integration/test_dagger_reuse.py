"""A killed DAgger session's name can be used again, through the real CLI: the kill leaves
drives and a session mark; the next session of that name clears them and runs to the end. A
session of the same name that still runs is refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from multinet.checkpoints import save_checkpoint
from multinet.nets import NetConfig, build_net
from multinet.sim import World, drive_expert

DAGGER = ["--name", "s", "--iterations", "1", "--model", "left", "--modes", "direct",
          "--epochs", "1", "--batch-size", "8", "--moments-per-epoch", "16", "--threads", "1",
          "--segment-frames", "60", "--routes", "1", "--distance", "0", "--seconds", "4"]


def _workspace(tmp_path: Path) -> Path:
    """A recorded expert run and a model that steers hard left (the safety driver corrects it)."""
    ws = tmp_path / "ws"
    drive_expert(World.generate(0), 0, seconds=8.0, out_path=ws / "runs" / "expert.h5", seed=1)
    net = build_net(NetConfig(kind="multinet", mode_names=("direct",))).eval()
    with torch.no_grad():
        net.head.fc2.weight.zero_()
        net.head.fc2.bias[:10], net.head.fc2.bias[10:] = 0.0, 0.75
    save_checkpoint(ws / "models" / "left.safetensors", net,
                    {"kind": "multinet", "modes": ["direct"], "epoch": 1})
    return ws


def _dagger(ws: Path) -> list[str]:
    return [sys.executable, "-m", "viewer.cli", "dagger", str(ws), *DAGGER]


@pytest.mark.slow
def test_a_killed_session_name_is_used_again(tmp_path: Path):
    ws = _workspace(tmp_path)
    log = tmp_path / "first.log"
    with open(log, "w") as out:
        # its drive lasts 10 simulated minutes (a later flag wins), so it is still driving when
        # the second asks, however slowly that one starts on a loaded machine; it is killed
        first = subprocess.Popen([*_dagger(ws), "--seconds", "600"], stdout=out,
                                 stderr=subprocess.STDOUT, start_new_session=True)
    drives = ws / "runs" / "dagger" / "s"
    deadline = time.monotonic() + 120
    while not (drives.is_dir() and any(drives.rglob("*"))):
        assert first.poll() is None, log.read_text()[-2000:]
        assert time.monotonic() < deadline, "the first session never started driving"
        time.sleep(0.1)
    # while it runs, the same name is refused with the reason
    again = subprocess.run(_dagger(ws), capture_output=True, text=True, timeout=120)
    assert first.poll() is None, log.read_text()[-2000:]  # still running: the premise holds
    assert again.returncode == 2 and "is running" in again.stderr, again.stderr
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    assert drives.is_dir()  # the kill left its drives
    # the next session of that name clears what the killed one left, and finishes
    done = subprocess.run(_dagger(ws), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "a killed session named 's' was cleared" in done.stderr + done.stdout
    assert (ws / "models" / "s-it1.safetensors").is_file()
    # (that a finished session's name stays taken: tests/unit/multinet/test_dagger.py)
