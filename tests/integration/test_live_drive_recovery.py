"""A live drive whose server is killed with SIGKILL is not lost: the next start recovers it.

A real `multinet-view serve` drives a model live; the test kills its whole process group with
SIGKILL mid-drive, so the run is only a `.partial` file. The next server on the same workspace
publishes the partial file's whole frames as a valid run, says so in its log and in the run's
`recovered` attribute, and lists it (issue 19 item 13). The salvage itself is also tested on
partial files left by a real writer process killed with SIGKILL, and on damaged ones.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import httpx
import numpy as np
import pytest

from multinet.recovery import RecoveryError, _cleared_superblock, recover_partial
from multinet.runs import Run
from multinet.validate import validate
from tests.integration.conftest import make_workspace, start_server, stop_server

MODEL = "multinet_test"


@pytest.mark.slow
def test_a_killed_drive_is_recovered_on_the_next_start(tmp_path: Path) -> None:
    workspace = make_workspace(tmp_path / "ws")
    server = start_server(workspace, "--no-rerun", "--no-viser")
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=30) as api:
            r = api.post("/drive", json={"model": MODEL, "unattended_s": 120, "start_s": 5.0})
            assert r.status_code == 201, r.text
            deadline = time.monotonic() + 60
            while (frames := api.get("/drive").json()["frames"]) < 100:
                assert time.monotonic() < deadline, "the drive did not get going"
                time.sleep(0.1)
        os.killpg(server.proc.pid, signal.SIGKILL)  # no finally, no close: kill -9
        server.proc.wait(10)
    finally:
        stop_server(server.proc)
    live = workspace / "runs" / "live"
    partials = list(live.glob(".*.partial"))
    assert len(partials) == 1 and not list(live.glob("*.h5")), list(live.iterdir())

    again = start_server(workspace, "--no-rerun", "--no-viser")
    try:
        assert "recovered the live drive" in again.output()
        assert not list(live.glob(".*.partial"))
        (path,) = live.glob("*.h5")
        assert validate(path) == []
        with Run(path) as run:
            note = run.attrs["recovered"]
            assert note["from"] == partials[0].name and note["frames"] == len(run)
            assert frames - 60 <= len(run) <= note["frames_declared"]  # flushed each second
            assert "killed" in note["reason"]
            assert run.frame(len(run) - 1, "left").shape == (run.height, run.width, 3)
        with httpx.Client(base_url=f"{again.url}/api/v1", timeout=30) as api:
            names = {r["name"] for r in api.get("/runs").json()}
            assert f"live--{path.stem}" in names
            assert api.get(f"/runs/live--{path.stem}/frames/{len(run) - 1}").status_code == 200
    finally:
        stop_server(again.proc)


WRITER = """
import sys, time, numpy as np
from multinet.runs import RunWriter
w = RunWriter(sys.argv[1], source="test")
img = np.full((94, 168, 3), 90, np.uint8)
for i in range(int(sys.argv[2])):
    w.append(img, img, timestamp=i / 30, steer=0.5, motor=0.6, behavioral=0)
    if (i + 1) % 30 == 0:
        w.flush()
print("written", flush=True)
time.sleep(60)
"""


def killed_writer(folder: Path, frames: int) -> Path:
    """The partial file a real writer process leaves when killed with SIGKILL."""
    folder.mkdir(exist_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(folder / "r.h5"), str(frames)],
                            stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": os.getcwd()})
    assert proc.stdout.readline().strip() == "written"
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    proc.stdout.close()
    return next(p for p in folder.glob(".r.h5.*.partial") if f".{proc.pid}." in p.name)


def test_the_flushed_frames_of_a_killed_writer_become_a_valid_run(tmp_path: Path) -> None:
    partial = killed_writer(tmp_path / "a", 100)  # flushed at 30, 60, 90; 10 only in memory
    done = recover_partial(partial, note={"reason": "test"})
    assert done.path == tmp_path / "a" / "r.h5" and done.frames == 90 and not partial.exists()
    assert validate(done.path) == []
    with Run(done.path) as run:
        assert len(run) == 90 and run.attrs["recovered"]["reason"] == "test"
        assert abs(float(run.frame(89, "right").mean()) - 90) < 2  # the writer's pixels
    first, second = killed_writer(tmp_path / "b", 40), killed_writer(tmp_path / "b", 31)
    assert recover_partial(first).path == tmp_path / "b" / "r.h5"
    taken = recover_partial(second)  # the name is taken now: published beside it
    assert taken.path == tmp_path / "b" / "r-recovered.h5" and taken.frames == 30


def damaged(partial: Path) -> h5py.File:
    """Open a killed writer's partial file for writing, as after `h5clear`."""
    with open(partial, "r+b") as fh:
        head = fh.read(64)
        fh.seek(0)
        fh.write(_cleared_superblock(head))
    return h5py.File(partial, "r+")


def test_damaged_partial_files_keep_only_whole_frames_or_are_refused(tmp_path: Path) -> None:
    partial = killed_writer(tmp_path / "a", 60)
    with damaged(partial) as f:  # a block half written: sizes ahead of the JPEG data
        for key, values in (("camera/timestamp", 2 + np.arange(15) / 30),
                            ("control/steer", np.full(15, 0.5)),
                            ("control/motor", np.full(15, 0.5)),
                            ("mode/behavioral", np.zeros(15)), ("mode/operation", np.zeros(15))):
            f[key].resize(75, axis=0)
            f[key][60:] = values
        for side in ("left", "right"):
            off = f[f"camera/{side}_offsets"]
            end = int(off[60])
            off.resize(76, axis=0)
            off[61:] = end + 10**6 + np.arange(15)  # past the end of the stream
    done = recover_partial(partial)
    assert done.frames == 60 and done.declared == 75 and validate(done.path) == []

    partial = killed_writer(tmp_path / "b", 60)
    with damaged(partial) as f:  # timestamps that stop increasing: a block not yet written
        f["camera/timestamp"][45:] = 0.0
    done = recover_partial(partial)
    assert done.frames == 45 and validate(done.path) == []

    partial = killed_writer(tmp_path / "c", 60)
    with damaged(partial) as f:  # hostile: 10^12 frames declared (nothing behind them)
        for key in ("camera/timestamp", "control/steer", "control/motor", "mode/behavioral",
                    "mode/operation", "camera/left_offsets", "camera/right_offsets",
                    "camera/left", "camera/right"):
            f[key].resize(10**12, axis=0)
    done = recover_partial(partial)  # read within the file's size: no 8 TB read
    assert done.frames == 60 and done.declared == 10**12 and validate(done.path) == []

    junk = tmp_path / ".x.h5.123.0123abcd.partial"
    junk.write_bytes(b"\x89HDF not really")
    with pytest.raises(RecoveryError, match="cannot be read"):
        recover_partial(junk)
    assert junk.exists() and not (tmp_path / "x.h5").exists()
