"""The embedded viewers (Rerun web viewer, viser) served and following a selection, and .rrd
recordings exported as jobs, listed, downloaded and read back with Rerun's own reader."""

from __future__ import annotations

import time

import httpx
import pytest


def wait_for_viewers(client: httpx.Client, timeout: float = 90) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        views = client.get("/api/v1/views").json()
        if "starting" not in (views["rerun"]["reason"], views["viser"]["reason"]):
            return views
        assert time.monotonic() < deadline, views
        time.sleep(0.2)


def test_views_are_served(client):
    views = wait_for_viewers(client)
    for name in ("rerun", "viser"):
        assert views[name]["available"], views[name]["reason"]
        page = httpx.get(client.base_url.join(views[name]["url"]), timeout=20)
        assert page.status_code == 200 and "<html" in page.text.lower()
    assert views["rerun"]["url"].startswith("/rerun/")  # Rerun: on the API's own port
    assert views["viser"]["url"].startswith("http://127.0.0.1:")


def test_select_moves_the_viewers(client):
    wait_for_viewers(client)
    before = client.get("/api/v1/views").json()["rerun"]["generation"]
    body = {"run": "drive", "frame": 12, "models": ["multinet_test"]}
    r = client.post("/api/v1/views/select", json=body)
    assert r.status_code == 200 and r.json()["selection"] == {**body, "counterfactual": False}
    deadline = time.monotonic() + 60
    while client.get("/api/v1/views").json()["rerun"]["generation"] == before:
        assert time.monotonic() < deadline, "Rerun never showed the selected run"
        time.sleep(0.2)


@pytest.mark.parametrize(
    "body",
    [
        {"run": "nope", "frame": 0, "models": []},
        {"run": "drive", "frame": 90, "models": []},
        {"run": "drive", "frame": 0, "models": ["nope"]},
    ],
)
def test_select_errors_are_404(client, body):
    assert client.post("/api/v1/views/select", json=body).status_code == 404


def test_export_a_recording_and_read_it_back(client, tmp_path):
    from rerun.chunk import RrdReader

    r = client.post("/api/v1/recordings", json={"run": "expert", "models": ["multinet_test"]})
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]
    deadline = time.monotonic() + 240
    while (job := client.get(f"/api/v1/jobs/{job_id}").json())["state"] in ("queued", "running"):
        assert time.monotonic() < deadline
        time.sleep(0.2)
    assert job["state"] == "succeeded", client.get(f"/api/v1/jobs/{job_id}/log").text
    assert "recordings/expert.rrd" in job["result"]["files"]
    listed = {r["name"]: r for r in client.get("/api/v1/recordings").json()}
    assert listed["expert.rrd"]["size"] > 0
    download = client.get("/api/v1/recordings/expert.rrd")
    assert download.status_code == 200
    assert "attachment" in download.headers["content-disposition"]
    path = tmp_path / "expert.rrd"
    path.write_bytes(download.content)
    assert len(download.content) == listed["expert.rrd"]["size"]
    reader = RrdReader(path)
    assert reader.recordings()
    entities = {str(chunk.entity_path) for chunk in reader.stream()}
    assert any("camera/left" in e for e in entities), entities
    assert any("multinet_test" in e for e in entities), entities


def test_recording_errors(client):
    assert client.post("/api/v1/recordings", json={"run": "nope"}).status_code == 404
    body = {"run": "expert", "models": ["nope"]}
    assert client.post("/api/v1/recordings", json=body).status_code == 404
    assert client.get("/api/v1/recordings/nope.rrd").status_code == 404
    assert client.get("/api/v1/recordings/expert.h5").status_code == 404
