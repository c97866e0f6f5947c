"""Rerun: real recordings written, verified by `rerun rrd verify`, read back and checked; the
service that serves the shown run as a file (no port of its own) and the web viewer's files
copied out of the wheel."""

from __future__ import annotations

import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import rerun as rr

from multinet.runs import Run, decode_jpeg
from tests.conftest import known_frame
from viewer.rerun_view import (
    PortInUseError,
    RerunService,
    export_rrd,
    pick_port,
)
from viewer.rerun_web import extract_viewer_files, rerun_executable, viewer_files_ready


def read_back(path: Path) -> dict[str, dict[str, list]]:
    """entity path -> column name -> values over all its (non-static) rows, in frame order."""
    out: dict[str, dict[str, list]] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name in ("log_time", "log_tick"):  # rr.log's own timelines (live rows)
                continue
            if name == "rerun.controls.RowId" or (chunk.is_static and name != "static"):
                if chunk.is_static:
                    cols.setdefault("static:" + name, []).extend(batch.column(name).to_pylist())
                continue
            col = batch.column(name)
            values = col.cast("int64").to_pylist() if name == "time" else col.to_pylist()
            cols.setdefault(name, []).extend(values)
    return out


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(rerun_executable()), "rrd", "verify", str(path)],
                          capture_output=True, text=True, timeout=60)


@pytest.fixture
def jpeg_run(make_run):
    n = 48
    behavioral = np.array([0] * 20 + [2] * 16 + [1] * 12)
    operation = np.array([1] * 30 + [2] * 6 + [1] * 12)
    steer = 0.5 + 0.2 * np.sin(np.arange(n) / 6)
    return make_run(n=n, behavioral=behavioral, operation=operation, steer=steer,
                    encoding="jpeg", name="jpeg.h5")


def test_export_holds_the_run_and_predictions(jpeg_run, tmp_path):
    n = 48
    pred = np.full((n, 20), np.nan)
    pred[5:40, :10], pred[5:40, 10:] = 0.45, 0.62  # straight-ish and forward: a visible path
    other = pred.copy()
    other[5:40, :10] = 0.7
    out = export_rrd(jpeg_run, tmp_path / "out.rrd",
                     predictions={"multinet_s0": pred, "mtl s0": other})
    assert verify(out).returncode == 0, verify(out).stderr
    data = read_back(out)
    with Run(jpeg_run) as run:
        for side in ("left", "right"):
            cam = data[f"/camera/{side}"]
            assert cam["frame"] == list(range(n))
            blobs = cam["EncodedImage:blob"]
            assert len(blobs) == n
            assert bytes(blobs[0][0]) == run.jpeg(0, side)  # the stored bytes, not re-encoded
            assert bytes(blobs[-1][0]) == run.jpeg(n - 1, side)
        steer = data["/steer/ground_truth"]
        assert steer["frame"] == list(range(n))
        values = [v[0] for v in steer["Scalars:scalars"]]
        np.testing.assert_allclose(values, run.steer, atol=1e-6)
        assert steer["time"][1] == pytest.approx(1e9 / 30, rel=1e-6)  # ns since frame 0
    # a prediction is drawn at the frame it predicts first (moment t -> t + 1)
    p = data["/steer/multinet_s0"]
    assert p["frame"] == list(range(6, 41))
    np.testing.assert_allclose([v[0] for v in p["Scalars:scalars"]], 0.45)
    assert data["/motor/mtl\\ s0"]["frame"] == list(range(6, 41))
    strips = data["/camera/left/path/multinet_s0"]
    assert strips["frame"] == list(range(5, 40))
    first = strips["LineStrips2D:strips"][0]
    assert len(first) == 1 and len(first[0]) >= 2  # one strip of visible points
    u = [pt[0] for pt in first[0]]
    assert all(np.isfinite(u))
    gt = data["/camera/right/path/ground_truth"]
    assert gt["frame"] == list(range(n))
    # mode lanes change at segment starts; correction lane opens and closes
    lanes = data["/modes/behavioral"]
    assert lanes["frame"] == [0, 20, 36]
    assert [s[0] for s in lanes["StateChange:state"]] == ["direct", "furtive", "follow"]
    corr = data["/modes/correction"]
    assert corr["frame"] == [0, 30, 36]
    assert [s[0] for s in corr["StateChange:state"]] == ["", "correction", ""]
    assert rr.chunk.RrdReader(out).blueprints(), "the blueprint travels with the recording"
    assert not list(tmp_path.glob(".*partial"))


def test_raw_runs_are_encoded_and_labels_apply(make_run, tmp_path):
    path = make_run(n=12, encoding="raw")
    behavioral = np.array([1] * 12)
    out = export_rrd(path, tmp_path / "raw.rrd", behavioral=behavioral)
    data = read_back(out)
    img = decode_jpeg(bytes(data["/camera/left"]["EncodedImage:blob"][7][0]))
    assert np.abs(img.astype(int) - known_frame(7, 0)).max() <= 6
    assert [s[0] for s in data["/modes/behavioral"]["StateChange:state"]] == ["follow"]


def test_export_is_atomic(jpeg_run, tmp_path):
    out = tmp_path / "keep.rrd"
    out.write_bytes(b"original")
    with pytest.raises(FileExistsError):
        export_rrd(jpeg_run, out)
    assert out.read_bytes() == b"original"

    def interrupt(fraction: float) -> None:
        raise KeyboardInterrupt

    target = tmp_path / "never.rrd"
    with pytest.raises(KeyboardInterrupt):
        export_rrd(jpeg_run, target, progress=interrupt)
    with pytest.raises(ValueError, match=r"must be \(48, 20\)"):
        export_rrd(jpeg_run, target, predictions={"bad": np.zeros((48, 3))})
    assert not target.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jpeg.h5", "keep.rrd"]
    export_rrd(jpeg_run, out, overwrite=True)
    assert verify(out).returncode == 0


def test_service_opens_no_port_and_keeps_only_the_shown_run(jpeg_run, make_run, tmp_path):
    other = make_run(n=10, encoding="jpeg", name="other.h5")
    me = psutil.Process()
    before = {c.laddr for c in me.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}
    with RerunService(tmp_path / "cache", retire_s=0.5) as service:
        assert service.viewer_url == "/rerun/" and service.recording_url is None
        service.show_run(jpeg_run)
        first = service.recording_file(1)
        assert first is not None and verify(first).returncode == 0
        assert service.viewer_url == "/rerun/?url=%2Fapi%2Fv1%2Frerun%2Frecordings%2F1.rrd"
        service.show_run(other)
        assert service.generation == 2 and service.current_run == other
        assert service.recording_file(1) == first  # kept: a page may just have been told of it
        time.sleep(0.5)
        service.show_run(jpeg_run)
        assert service.recording_file(1) is None and not first.exists()  # released
        data = read_back(service.recording_file(2))
        assert data["/camera/left"]["frame"] == list(range(10))
        assert sorted(p.name for p in service.folder.iterdir()) == ["2.rrd", "3.rrd"]
        live = service.open_live()
        assert live.url == f"/api/v1/rerun/live/{live.token}.rrd"
        assert service.live_stream(live.token) is live
        service.close_live(live)
        assert live.ended.is_set() and service.live_stream(live.token) is None
        now = {c.laddr for c in me.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}
        assert now == before, "Rerun must open no port"
        folder = service.folder
    assert folder is not None and not folder.exists()  # its files go with it


def test_viewer_files_come_from_the_wheel(tmp_path):
    target = tmp_path / "viewer"
    extract_viewer_files(target)
    assert viewer_files_ready(target)
    assert (target / "re_viewer_bg.wasm").read_bytes()[:4] == b"\0asm"
    assert b"WebHandle" in (target / "re_viewer.js").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["viewer"]  # no partial folder left


def test_taken_port_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is not available"):
            pick_port("127.0.0.1", port, "viser")
