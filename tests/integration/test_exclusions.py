"""Exclusions and review marks over real HTTP: round trip, one undo stack with mode edits, 409
when stale, 422 with a reason for bad ranges, and /scores leaving excluded moments out."""

from __future__ import annotations

import time

import httpx
import pytest

from multinet.moments import MomentConfig
from multinet.predict import split_moments
from tests.integration.conftest import write_run


@pytest.fixture
def fresh_run(workspace, client):
    """A run of our own, so edits here do not disturb the other tests."""
    path = write_run(workspace / "runs" / "curated.h5", n=90)
    yield "curated", path
    for p in path.parent.glob("curated.*"):
        p.unlink()


def test_exclusions_and_reviews_round_trip_with_one_undo_stack(client, fresh_run):
    name, _ = fresh_run
    base = f"/api/v1/runs/{name}/labels"
    assert client.get(base).json()["exclusions"] == []
    r = client.post(f"{base}/exclusions",
                    json={"start": 10, "stop": 30, "reason": "lens fogged", "version": 0})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["version"] == 1
    assert body["exclusions"] == [{"start": 10, "stop": 30, "reason": "lens fogged"}]
    assert body["edits"][0]["kind"] == "exclude" and body["edits"][0]["reason"] == "lens fogged"
    body = client.post(f"{base}/exclusions",
                       json={"start": 15, "stop": 20, "include": True, "version": 1}).json()
    assert body["exclusions"] == [{"start": 10, "stop": 15, "reason": "lens fogged"},
                                  {"start": 20, "stop": 30, "reason": "lens fogged"}]
    body = client.post(f"{base}/edits",
                       json={"start": 0, "stop": 5, "mode": "furtive", "version": 2}).json()
    body = client.post(f"{base}/reviews", json={"start": 40, "stop": 60, "version": 3}).json()
    assert body["reviewed"] == [{"start": 40, "stop": 60}] and body["version"] == 4
    assert [e["kind"] for e in body["edits"]] == ["exclude", "include", "mode", "review"]
    assert client.get(base).json() == body  # what a fresh read sees
    # one undo stack: review, then the mode edit, then the inclusion
    for version, left in ((4, "mode"), (5, "include"), (6, "exclude")):
        undone = client.post(f"{base}/undo", json={"version": version}).json()
        assert undone["edits"][-1]["kind"] == left
    assert undone["exclusions"] == [{"start": 10, "stop": 30, "reason": "lens fogged"}]
    assert undone["reviewed"] == [] and undone["segments"][0]["mode"] == "direct"


def test_stale_marks_are_409_and_change_nothing(client, fresh_run):
    name, _ = fresh_run
    base = f"/api/v1/runs/{name}/labels"
    client.post(f"{base}/exclusions", json={"start": 0, "stop": 5, "version": 0})
    for url, body in ((f"{base}/exclusions", {"start": 6, "stop": 9, "version": 0}),
                      (f"{base}/reviews", {"start": 6, "stop": 9, "version": 0})):
        r = client.post(url, json=body)
        assert r.status_code == 409 and "version 0" in r.json()["detail"]
    labels = client.get(base).json()
    assert labels["version"] == 1 and labels["reviewed"] == []
    assert labels["exclusions"] == [{"start": 0, "stop": 5, "reason": ""}]


@pytest.mark.parametrize("url, edit, says", [
    ("exclusions", {"start": 10, "stop": 10, "version": 0}, "empty or outside"),
    ("exclusions", {"start": 80, "stop": 91, "version": 0}, "outside the run's 0..90"),
    ("exclusions", {"start": 0, "stop": 5, "reason": "x" * 201, "version": 0}, "201"),
    ("exclusions", {"start": -1, "stop": 5, "version": 0}, "start"),
    ("exclusions", {"start": 0, "stop": 5}, "version"),
    ("reviews", {"start": 5, "stop": 2, "version": 0}, "empty or outside"),
    ("reviews", {"start": 0, "stop": 5, "reviewed": "maybe", "version": 0}, "reviewed"),
])
def test_bad_marks_are_422_with_a_reason(client, fresh_run, url, edit, says):
    name, _ = fresh_run
    r = client.post(f"/api/v1/runs/{name}/labels/{url}", json=edit)
    assert r.status_code == 422, r.text
    assert says in r.text
    assert client.get(f"/api/v1/runs/{name}/labels").json()["version"] == 0


def _scores(client: httpx.Client, name: str) -> dict:
    deadline = time.monotonic() + 120
    while True:
        r = client.get(f"/api/v1/runs/{name}/scores",
                       params={"models": "multinet_test", "split": "all"})
        if r.status_code != 202:
            assert r.status_code == 200, r.text
            return r.json()
        assert time.monotonic() < deadline, r.text
        time.sleep(0.1)


def test_scores_leave_excluded_moments_out_and_undo_brings_them_back(client, fresh_run):
    name, path = fresh_run
    before = _scores(client, name)["models"]["multinet_test"]["losses"]["all"]["n"]
    assert before == len(split_moments(path, MomentConfig())["all"]) > 0
    client.post(f"/api/v1/runs/{name}/labels/exclusions",
                json={"start": 30, "stop": 40, "version": 0})
    after = _scores(client, name)
    assert after["labels_version"] == 1
    n = after["models"]["multinet_test"]["losses"]["all"]["n"]
    assert n == before - 21  # moments t = 20 .. 40 use a frame of 30..39 (t-1 .. t+10)
    client.post(f"/api/v1/runs/{name}/labels/undo", json={"version": 1})
    assert _scores(client, name)["models"]["multinet_test"]["losses"]["all"]["n"] == before
