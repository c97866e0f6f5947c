"""Runs over real HTTP: the list, one run, signals, frames with caching headers, and errors."""

from __future__ import annotations

import numpy as np
import simplejpeg

from multinet.runs import Run


def test_health_names_the_workspace(client, workspace):
    body = client.get("/api/v1/health").json()
    assert body["status"] == "ok"
    assert body["workspace"] == str(workspace.resolve())
    assert body["runs"] == 5


def test_runs_list_summaries(client):
    runs = {r["name"]: r for r in client.get("/api/v1/runs").json()}
    assert set(runs) == {"broken", "dagger--r1", "drive", "expert", "raw"}
    drive = runs["drive"]
    assert drive["frames"] == 90 and abs(drive["duration_s"] - 3.0) < 1e-6
    assert drive["correction_segments"] == [[20, 30], [60, 65]] and drive["corrections"] == 2
    # autonomy = (1 - correction time / elapsed time) x 100 = (1 - 15/90) x 100
    assert abs(drive["autonomy"] - (1 - 15 / 90) * 100) < 1e-6
    assert runs["expert"]["autonomy"] is None
    assert set(runs["expert"]["mode_seconds"]) == {"direct", "follow", "furtive"}
    assert (drive["width"], drive["height"]) == (168, 94)
    assert runs["broken"]["error"] and runs["broken"]["frames"] == 0


def test_run_detail_has_segments_and_attrs(client):
    body = client.get("/api/v1/runs/drive").json()
    assert body["attrs"]["format"] == "multinet-run"
    assert [s["mode"] for s in body["behavioral_segments"]] == ["direct", "follow", "furtive"]
    assert body["operation_segments"][1] == {"start": 20, "stop": 30, "mode": "correctional"}
    assert body["behavioral_names"] == ["direct", "follow", "furtive"]


def test_signals_are_whole_arrays(client, workspace):
    body = client.get("/api/v1/runs/drive/signals").json()
    with Run(workspace / "runs" / "drive.h5") as run:
        np.testing.assert_allclose(body["steer"], run.steer, rtol=1e-6)
        np.testing.assert_allclose(body["timestamps"], run.timestamps)
        assert body["operation"] == run.operation.tolist()
    assert len(body["behavioral"]) == 90 and body["behavioral"][45] == 1


def test_frame_is_the_stored_jpeg(client, workspace):
    r = client.get("/api/v1/runs/drive/frames/7", params={"camera": "right"})
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    with Run(workspace / "runs" / "drive.h5") as run:
        assert r.content == run.jpeg(7, "right")
        assert r.headers["etag"] == f'"{run.run_id}-7-right"'
    assert "immutable" in r.headers["cache-control"]


def test_raw_run_frames_are_encoded(client):
    r = client.get("/api/v1/runs/raw/frames/3")
    img = simplejpeg.decode_jpeg(r.content)
    assert img.shape == (94, 168, 3)
    assert abs(int(img[..., 0].mean()) - 21) <= 3  # frame 3, red = 3 * 7


def test_frame_etag_gives_304(client):
    etag = client.get("/api/v1/runs/expert/frames/0").headers["etag"]
    r = client.get("/api/v1/runs/expert/frames/0", headers={"If-None-Match": etag})
    assert r.status_code == 304 and r.content == b""
    other = client.get("/api/v1/runs/expert/frames/1", headers={"If-None-Match": etag})
    assert other.status_code == 200


def test_subfolder_runs_are_named_with_dashes(client):
    assert client.get("/api/v1/runs/dagger--r1").json()["frames"] == 20


def test_errors(client):
    assert client.get("/api/v1/runs/nope").status_code == 404
    assert client.get("/api/v1/runs/nope/frames/0").status_code == 404
    assert client.get("/api/v1/runs/drive/frames/90").status_code == 404
    assert client.get("/api/v1/runs/drive/frames/-1").status_code == 404
    assert client.get("/api/v1/runs/drive/frames/abc").status_code == 422
    assert client.get("/api/v1/runs/drive/frames/99999999999999").status_code == 422
    assert client.get("/api/v1/runs/drive/frames/0", params={"camera": "top"}).status_code == 422
    broken = client.get("/api/v1/runs/broken")
    assert broken.status_code == 422 and "not a readable HDF5 file" in broken.json()["detail"]
    for path in ("/api/v1/runs/nope", "/api/v1/runs/drive/frames/90"):
        assert client.get(path).json()["detail"]  # every error says why


def test_new_run_appears_without_restart(client, workspace):
    from tests.integration.conftest import write_run

    write_run(workspace / "runs" / "late.h5", n=12)
    try:
        assert client.get("/api/v1/runs/late").json()["frames"] == 12
    finally:
        (workspace / "runs" / "late.h5").unlink()
    assert client.get("/api/v1/runs/late").status_code == 404
