"""Labels over real HTTP: read, edit on a named version, 409 when stale, 422 bad range, undo."""

from __future__ import annotations

import pytest

from tests.integration.conftest import write_run


@pytest.fixture
def fresh_run(workspace, client):
    """A run of our own, so edits here do not disturb the other tests."""
    path = write_run(workspace / "runs" / "labelled.h5", n=60)
    yield "labelled"
    for p in path.parent.glob("labelled.*"):
        p.unlink()


def test_edit_undo_and_stale(client, fresh_run):
    base = f"/api/v1/runs/{fresh_run}/labels"
    labels = client.get(base).json()
    assert labels["version"] == 0 and labels["edits"] == []
    r = client.post(f"{base}/edits", json={"start": 5, "stop": 15, "mode": "furtive", "version": 0})
    assert r.status_code == 200
    body = r.json()
    assert body["version"] == 1 and body["edits"][0]["mode"] == "furtive"
    assert body["segments"][:3] == [
        {"start": 0, "stop": 5, "mode": "direct"},
        {"start": 5, "stop": 15, "mode": "furtive"},
        {"start": 15, "stop": 20, "mode": "direct"},
    ]
    # a second tab still on version 0 is refused, with the reason
    stale = client.post(
        f"{base}/edits", json={"start": 0, "stop": 2, "mode": "follow", "version": 0}
    )
    assert stale.status_code == 409 and "version 0" in stale.json()["detail"]
    # the effective labels flow into signals and the run summary
    signals = client.get(f"/api/v1/runs/{fresh_run}/signals").json()
    assert signals["behavioral"][5:15] == [2] * 10 and signals["recorded_behavioral"][5] == 0
    summary = client.get(f"/api/v1/runs/{fresh_run}").json()
    assert summary["labels_version"] == 1
    assert (
        abs(summary["mode_seconds"]["furtive"] - 30 / 30) < 1e-6
    )  # 20 recorded + 10 edited frames
    undone = client.post(f"{base}/undo", json={"version": 1})
    assert (
        undone.status_code == 200 and undone.json()["version"] == 2 and undone.json()["edits"] == []
    )
    assert client.post(f"{base}/undo", json={"version": 1}).status_code == 409  # stale
    nothing = client.post(f"{base}/undo", json={"version": 2})
    assert nothing.status_code == 409 and "nothing to undo" in nothing.json()["detail"]


@pytest.mark.parametrize(
    "edit",
    [
        {"start": 10, "stop": 10, "mode": "direct", "version": 0},  # empty
        {"start": 50, "stop": 61, "mode": "direct", "version": 0},  # past the end
        {"start": 0, "stop": 5, "mode": "sideways", "version": 0},  # no such mode
        {"start": -1, "stop": 5, "mode": "direct", "version": 0},  # negative
        {"start": 0, "stop": 5, "mode": "direct"},  # no version
    ],
)
def test_bad_edits_are_422(client, fresh_run, edit):
    r = client.post(f"/api/v1/runs/{fresh_run}/labels/edits", json=edit)
    assert r.status_code == 422, r.text
    assert client.get(f"/api/v1/runs/{fresh_run}/labels").json()["version"] == 0


def test_damaged_sidecar_is_422_not_500(client, workspace, fresh_run):
    (workspace / "runs" / f"{fresh_run}.labels.json").write_text("{ not json")
    r = client.get(f"/api/v1/runs/{fresh_run}/labels")
    assert r.status_code == 422 and "labels" in r.json()["detail"]
    assert client.get(f"/api/v1/runs/{fresh_run}/signals").status_code == 422
    edit = {"start": 0, "stop": 5, "mode": "direct", "version": 0}
    assert client.post(f"/api/v1/runs/{fresh_run}/labels/edits", json=edit).status_code == 422
    listed = {r["name"]: r for r in client.get("/api/v1/runs").json()}[fresh_run]
    assert listed["error"]  # the list still answers, naming the problem
