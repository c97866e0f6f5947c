"""lerobot's own LeRobotDataset loads `export lerobot`'s dataset: the same frame count, values,
tasks and (within video loss) frames.

lerobot pins torch and torchvision versions of its own, so it is not a dependency of this
project: this test runs it in another interpreter, `MULTINET_LEROBOT_PYTHON` or the virtual
environment /work/venv-lerobot that tests/fixtures/README.md describes, or this one if it has
lerobot, and is skipped, saying so, where none has it. The layout is checked field by field
against a lerobot-written dataset in tests/unit/exporters/test_export_lerobot.py, which always
runs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from multinet.exporters.lerobot import export_lerobot
from multinet.labels import effective_behavioral
from multinet.runs import Run
from tests.unit.exporters.conftest import sim_runs  # noqa: F401 - the session fixture

VENV = Path("/work/venv-lerobot/bin/python")
VIDEO_MEAN = 5.0  # as tests/unit/exporters: AV1 crf 18 on 94x168 frames measures 3.0 levels

LOAD = r"""
import json, sys
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
root, frames_out = sys.argv[1], sys.argv[2]
ds = LeRobotDataset("multinet/export", root=root)
rows = []
left, right = [], []
for i in range(len(ds)):
    item = ds[i]
    rows.append({k: item[k].tolist() for k in ("action", "observation.state", "intervention",
                                               "operation_mode", "episode_index", "frame_index",
                                               "timestamp")} | {"task": item["task"]})
    left.append((item["observation.images.left"].numpy() * 255).round().astype("uint8"))
    right.append((item["observation.images.right"].numpy() * 255).round().astype("uint8"))
np.savez(frames_out, left=np.stack(left), right=np.stack(right))
print(json.dumps({"len": len(ds), "episodes": ds.num_episodes, "fps": ds.fps, "rows": rows}))
"""


def _lerobot_python() -> str | None:
    candidates = [os.environ.get("MULTINET_LEROBOT_PYTHON"), sys.executable, str(VENV)]
    for python in candidates:
        if python and Path(python).exists():
            probe = subprocess.run([python, "-c", "import lerobot.datasets.lerobot_dataset"],
                                   capture_output=True, timeout=300)
            if probe.returncode == 0:
                return python
    return None


@pytest.mark.slow
def test_lerobot_loads_our_export(sim_runs, tmp_path: Path) -> None:  # noqa: F811
    python = _lerobot_python()
    if python is None:
        pytest.skip("lerobot is not installed here (it pins its own torch); set "
                    "MULTINET_LEROBOT_PYTHON to an interpreter that has it, see "
                    "tests/fixtures/README.md. The layout test against a lerobot-written "
                    "dataset ran anyway.")
    out = export_lerobot(sim_runs, tmp_path / "dataset").path
    frames = tmp_path / "frames.npz"
    done = subprocess.run([python, "-c", LOAD, str(out), str(frames)], capture_output=True,
                          text=True, timeout=600, env={**os.environ, "PYTHONPATH": ""})
    assert done.returncode == 0, done.stderr[-3000:]
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    assert loaded["episodes"] == len(sim_runs) and loaded["fps"] == 30
    decoded = np.load(frames)
    k = 0
    for e, path in enumerate(sim_runs):
        with Run(path) as run:
            modes = effective_behavioral(run)
            assert sum(r["episode_index"] == e for r in loaded["rows"]) == len(run)
            for i in range(len(run)):
                row = loaded["rows"][k]
                # the exports' one convention, [-1, 1], as float32 (docs/EXPORT.md)
                want = [float(np.float32(2 * float(run.steer[i]) - 1)),
                        float(np.float32(2 * float(run.motor[i]) - 1))]
                assert row["action"] == want and row["observation.state"] == want
                assert row["operation_mode"] == int(run.operation[i])
                assert row["intervention"] == (int(run.operation[i]) == 2)
                assert row["task"] == run.behavioral_names[int(modes[i])]
                assert (row["episode_index"], row["frame_index"]) == (e, i)
                assert row["timestamp"] == pytest.approx(i / 30, abs=1e-6)
                for camera in ("left", "right"):
                    got = decoded[camera][k].transpose(1, 2, 0).astype(int)
                    assert np.abs(got - run.frame(i, camera)).mean() < VIDEO_MEAN
                k += 1
    assert loaded["len"] == k
