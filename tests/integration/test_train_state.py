"""A training resume state is data: a pickle of anything but tensors, or a symlink, is refused in
one line by the real CLI (exit 2), and nothing in it runs."""

from __future__ import annotations

import io
import os
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch

from tests.integration.conftest import write_run

TINY = ["--epochs", "1", "--batch-size", "6", "--moments-per-epoch", "12", "--segment-frames",
        "30", "--val-fraction", "0.5", "--threads", "1"]


class _Payload:
    """What a hostile state would run if it were unpickled: it makes a folder."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204 - pickle's protocol
        return (os.mkdir, (str(self.marker),))


def _torch_pickle(marker: Path) -> bytes:
    buf = io.BytesIO()
    torch.save({"format": "multinet-view train state v1", "rng": _Payload(marker)}, buf)
    return buf.getvalue()


STATES = {
    "torch zip with a pickled object": _torch_pickle,
    "plain pickle": lambda marker: pickle.dumps(_Payload(marker), protocol=2),
    "not a state at all": lambda marker: b"garbage" * 10,
}


@pytest.fixture
def workspace(tmp_path: Path) -> Path:
    ws = tmp_path / "ws"
    (ws / "runs").mkdir(parents=True)
    (ws / "models").mkdir()
    write_run(ws / "runs" / "a.h5", n=90)
    return ws


def _train(ws: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "viewer.cli", "train", str(ws), "--name", "x",
                           *TINY], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("kind", sorted(STATES))
def test_a_hostile_resume_state_is_refused_in_one_line(workspace: Path, tmp_path: Path, kind):
    marker = tmp_path / "pwned"
    (workspace / "models" / "x.state.pt").write_bytes(STATES[kind](marker))
    done = _train(workspace)
    assert done.returncode == 2, done.stderr[-2000:]
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    line = [ln for ln in done.stderr.splitlines() if ln.startswith("multinet-view train:")]
    assert len(line) == 1 and "x.state.pt" in line[0] and "--fresh" in line[0], done.stderr
    assert not marker.exists()  # nothing in the file ran
    assert not (workspace / "models" / "x.safetensors").exists()


def test_a_symlinked_resume_state_is_refused(workspace: Path, tmp_path: Path):
    outside = tmp_path / "elsewhere.pt"
    outside.write_bytes(_torch_pickle(tmp_path / "pwned"))
    (workspace / "models" / "x.state.pt").symlink_to(outside)
    done = _train(workspace)
    assert done.returncode == 2 and "symbolic link" in done.stderr, done.stderr[-2000:]


@pytest.mark.slow  # two trainings
def test_a_real_state_still_resumes(workspace: Path):
    first = _train(workspace)
    assert first.returncode == 0, first.stderr[-2000:]
    state = workspace / "models" / "x.state.pt"
    assert zipfile.is_zipfile(state)
    again = subprocess.run([sys.executable, "-m", "viewer.cli", "train", str(workspace), "--name",
                            "x", *TINY[2:], "--epochs", "2"], capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resuming x" in again.stdout + again.stderr
