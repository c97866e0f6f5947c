"""The health report and model provenance over real HTTP, on a workspace of its own.

The report finds a planted flicker and forgets it once the labels are fixed (its cache keys on
the labels digest); a model really trained for a few steps is stale after a label edit and
current again after the undo.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from multinet.checkpoints import read_meta
from multinet.runs import RunWriter
from tests.conftest import known_frame
from tests.health_runs import SAMPLE, copy_run, flicker_run
from tests.integration.conftest import start_server, stop_server


def tiny_run(path: Path, n: int = 60) -> Path:
    """60 real-size frames, modes in blocks: enough moments for a few training steps."""
    i = np.arange(n)
    with RunWriter(path, source="test") as w:
        for k in range(n):
            w.append(known_frame(k, 0), known_frame(k, 1), timestamp=k / 30,
                     steer=float(0.5 + 0.3 * np.sin(k / 7)), motor=0.6,
                     behavioral=int((i[k] // 20) % 3))
    return path


@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("health_ws")
    runs = root / "runs"
    runs.mkdir(parents=True)
    for name in ("sim-01-direct-day-expert", "sim-02-follow-day-wet-expert",
                 "sim-03-furtive-evening-expert"):
        copy_run(SAMPLE / f"{name}.h5", runs / f"{name}.h5")
    flicker_run(runs / "planted.h5")
    tiny_run(runs / "tiny.h5")
    p = subprocess.run(
        [sys.executable, "-m", "viewer.cli", "train", str(root), "--runs", "tiny", "--epochs", "1",
         "--name", "tiny-net", "--batch-size", "6", "--moments-per-epoch", "12",
         "--segment-frames", "30", "--val-fraction", "0.5", "--threads", "1"],
        capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return root


@pytest.fixture(scope="module")
def client(ws: Path) -> Iterator[httpx.Client]:
    server = start_server(ws)
    try:
        with server.client() as c:
            yield c
    finally:
        stop_server(server.proc)


def test_report_finds_the_planted_flicker(client: httpx.Client) -> None:
    body = client.get("/api/v1/health-report").json()
    runs = {r["run"]: r for r in body["runs"]}
    assert set(runs) == {"sim-01-direct-day-expert", "sim-02-follow-day-wet-expert",
                         "sim-03-furtive-evening-expert", "planted", "tiny"}
    planted = [f for f in runs["planted"]["findings"] if f["kind"] == "flicker"]
    assert [(f["start"], f["stop"], f["mode"]) for f in planted] == [(400, 410, "furtive")]
    assert runs["sim-01-direct-day-expert"]["findings"] == []
    assert body["counts"]["flicker"] >= 1 and body["thresholds"]["flicker_seconds"] == 1.0
    assert {m["mode"] for m in body["modes"]} == {"direct", "follow", "furtive"}
    one = client.get("/api/v1/health-report/planted").json()
    assert one["findings"] == runs["planted"]["findings"]


def test_report_follows_label_edits(client: httpx.Client) -> None:
    labels = client.get("/api/v1/runs/planted/labels").json()
    r = client.post("/api/v1/runs/planted/labels/edits",
                    json={"start": 400, "stop": 410, "mode": "direct",
                          "version": labels["version"]})
    assert r.status_code == 200, r.text
    fixed = client.get("/api/v1/health-report/planted").json()
    assert not [f for f in fixed["findings"] if f["kind"] == "flicker"]
    r = client.post("/api/v1/runs/planted/labels/undo", json={"version": r.json()["version"]})
    assert r.status_code == 200, r.text
    again = client.get("/api/v1/health-report/planted").json()
    assert [f["start"] for f in again["findings"] if f["kind"] == "flicker"] == [400]


def test_report_errors_are_4xx(client: httpx.Client) -> None:
    r = client.get("/api/v1/health-report/ghost")
    assert r.status_code == 404 and "ghost" in r.json()["detail"]
    assert client.get("/api/v1/health-report/..%2Fetc").status_code == 404


def test_a_model_trained_before_a_label_edit_is_stale_after_it(client: httpx.Client,
                                                               ws: Path) -> None:
    meta = read_meta(ws / "models" / "tiny-net.safetensors")
    (entry,) = meta["provenance"]["runs"]
    assert entry["run"] == "tiny" and entry["labels_version"] == 0 and len(entry["digest"]) == 16
    model = client.get("/api/v1/models/tiny-net").json()
    assert model["labels_changed"] is False and model["changed_runs"] == []
    assert model["provenance"]["digest"] == meta["provenance"]["digest"]

    labels = client.get("/api/v1/runs/tiny/labels").json()
    r = client.post("/api/v1/runs/tiny/labels/edits",
                    json={"start": 0, "stop": 20, "mode": "furtive", "version": labels["version"]})
    assert r.status_code == 200, r.text
    model = client.get("/api/v1/models/tiny-net").json()
    assert model["labels_changed"] is True and model["changed_runs"] == ["tiny"]
    listed = {m["name"]: m for m in client.get("/api/v1/models").json()}
    assert listed["tiny-net"]["labels_changed"] is True

    r = client.post("/api/v1/runs/tiny/labels/undo", json={"version": r.json()["version"]})
    assert r.status_code == 200, r.text
    assert client.get("/api/v1/models/tiny-net").json()["labels_changed"] is False

    # an exclusion changes what the model would train on too
    r = client.post("/api/v1/runs/tiny/labels/exclusions",
                    json={"start": 30, "stop": 40, "reason": "glare",
                          "version": r.json()["version"]})
    assert r.status_code == 200, r.text
    assert client.get("/api/v1/models/tiny-net").json()["changed_runs"] == ["tiny"]
    health = client.get("/api/v1/health-report/tiny").json()
    assert health["excluded_frames"] == 10
    r = client.post("/api/v1/runs/tiny/labels/undo", json={"version": r.json()["version"]})
    assert client.get("/api/v1/models/tiny-net").json()["labels_changed"] is False
