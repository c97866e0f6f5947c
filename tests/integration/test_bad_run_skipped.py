"""One bad run does not block workspace-wide work: the real CLI and a real server skip it.

The attack (issue 25, item 8): one unreadable or hostile run file in `runs/` made `train` with no
`--runs` exit 2, and the int8 gate fail for every model (all predictions fell back to fp32).
Now `train`, `evaluate`, `experiment` and `health` skip each bad run with one line, and a
model's int8 gate uses the readable runs it trained on.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.hostile_files import external_storage, write_plain
from tests.integration.conftest import make_workspace, start_server, stop_server, write_run
from tests.integration.test_progressive_int8 import MODEL, RUN, SAMPLE, _engine

TINY = ["--epochs", "1", "--batch-size", "6", "--moments-per-epoch", "12", "--segment-frames",
        "30", "--val-fraction", "0.5", "--threads", "1"]
BAD = ("broken.h5", "external.h5")  # not HDF5 at all; storage in another file


def _hostile(ws: Path) -> Path:
    """A workspace with good runs, `broken.h5` (make_workspace's) and a hostile run."""
    write_plain(ws / "runs" / "external.h5", edit=external_storage, outside=ws.parent / "out")
    return ws


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _hostile(make_workspace(tmp_path_factory.mktemp("badrun") / "workspace"))


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "viewer.cli", *args], capture_output=True,
                          text=True, timeout=900)


def _skipped(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("multinet-view: skipped ")]


def _assert_skipped_once_each(done: subprocess.CompletedProcess[str]) -> None:
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    lines = _skipped(done.stderr)
    for name in BAD:
        assert len([ln for ln in lines if f"skipped {name}:" in ln]) == 1, done.stderr[-3000:]
    assert len(lines) == len(BAD), lines


def test_train_with_no_runs_skips_each_bad_run_in_one_line(ws: Path) -> None:
    done = _cli("train", str(ws), "--name", "skips", *TINY)
    _assert_skipped_once_each(done)
    assert (ws / "models" / "skips.safetensors").is_file()


def test_evaluate_skips_each_bad_run_in_one_line(ws: Path) -> None:
    _assert_skipped_once_each(_cli("evaluate", str(ws), "--models", "multinet_test"))


def test_experiment_skips_each_bad_run_in_one_line(tmp_path: Path) -> None:
    ws = tmp_path / "workspace"  # runs long enough for every mode in both splits
    (ws / "runs").mkdir(parents=True)
    for name in ("long1", "long2"):
        write_run(ws / "runs" / f"{name}.h5", n=600)
    (ws / "runs" / "broken.h5").write_bytes(b"not an hdf5 file")
    _hostile(ws)
    _assert_skipped_once_each(_cli("experiment", str(ws), "--trials", "1", "--name", "e1",
                                   *TINY[:6], "--segment-frames", "30", "--val-fraction", "0.3",
                                   "--threads", "1"))


def test_health_lists_bad_runs_and_reports_the_rest(ws: Path) -> None:
    done = _cli("health", str(ws))
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr[-2000:]
    assert "expert" in done.stdout and "broken" in done.stdout, done.stdout[-2000:]


def test_a_run_named_with_runs_is_still_an_error(ws: Path) -> None:
    done = _cli("train", str(ws), "--runs", "broken", "expert", "--name", "named", *TINY)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr[-2000:]


@pytest.mark.slow
def test_the_int8_gate_of_a_model_is_not_blocked_by_a_bad_run(tmp_path: Path) -> None:
    if not any((SAMPLE / "runs").glob("*.h5")):
        pytest.skip("no sample runs")
    ws = tmp_path / "ws"
    shutil.copytree(SAMPLE / "runs", ws / "runs")
    (ws / "models").mkdir()
    shutil.copy(SAMPLE / "models" / f"{MODEL}.safetensors", ws / "models")
    (ws / "runs" / "broken.h5").write_bytes(b"not an hdf5 file")
    _hostile(ws)
    server = start_server(ws, "--no-rerun", "--no-viser", int8=True)
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60) as api:
            r = api.get(f"/runs/{RUN}/predictions", params={"model": MODEL})
            assert r.status_code in (200, 202)  # asking starts the gate
            engine = _engine(api, 600)
            assert "could not be prepared" not in engine["reason"], engine["reason"]
            assert engine["path"] == "int8", engine["reason"]
    finally:
        stop_server(server.proc)
