"""The runs list at scale over real HTTP: filter by mode, condition, source, autonomy and date,
search, sort, and thumbnails (small JPEGs of a real frame)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
import simplejpeg

from multinet.runs import Run
from tests.health_runs import SAMPLE, copy_run
from tests.integration.conftest import start_server, stop_server


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    root = tmp_path_factory.mktemp("runs_list")
    runs = root / "runs"
    runs.mkdir()
    # the sample's own conditions and dates come along: day 2019-08-19, day-wet 2019-04-22,
    # evening 2019-12-02, day 2019-10-11 (autonomous, 86 % autonomy)
    copy_run(SAMPLE / "sim-01-direct-day-expert.h5", runs / "a-direct.h5", source="multinet.sim")
    copy_run(SAMPLE / "sim-02-follow-day-wet-expert.h5", runs / "b-follow.h5",
             source="donkeycar tub /data/tub_3")
    shutil.copy(SAMPLE / "sim-03-furtive-evening-expert.h5", runs / "c-furtive.h5")  # real frames
    copy_run(SAMPLE / "sim-07-direct-day-autonomous.h5", runs / "d-auto.h5",
             source="multinet.sim")
    (runs / "e-broken.h5").write_bytes(b"not a run")
    server = start_server(root)
    try:
        with server.client() as c:
            yield c
    finally:
        stop_server(server.proc)


def names(client: httpx.Client, **params: str) -> list[str]:
    r = client.get("/api/v1/runs", params=params)
    assert r.status_code == 200, r.text
    return [run["name"] for run in r.json()]


def test_no_query_lists_everything_by_name(client: httpx.Client) -> None:
    assert names(client) == ["a-direct", "b-follow", "c-furtive", "d-auto", "e-broken"]
    run = client.get("/api/v1/runs").json()[1]
    assert (run["condition"], run["created"]) == ("day-wet", "2019-04-22T16:31:00+00:00")


def test_filters(client: httpx.Client) -> None:
    assert names(client, mode="furtive") == ["c-furtive"]
    assert names(client, mode="direct") == ["a-direct", "d-auto"]
    assert names(client, condition="day") == ["a-direct", "d-auto"]
    assert names(client, source="donkeycar") == ["b-follow"]
    assert names(client, expert="true") == ["a-direct", "b-follow", "c-furtive"]
    assert names(client, expert="false") == ["d-auto"]
    assert names(client, autonomy_min="85") == ["d-auto"]
    assert names(client, autonomy_max="85") == []
    assert names(client, created_from="2019-08-01", created_to="2019-10-11") == [
        "a-direct", "d-auto"]
    assert names(client, mode="direct", condition="day", expert="true") == ["a-direct"]


def test_search(client: httpx.Client) -> None:
    assert names(client, q="FOLLOW") == ["b-follow"]
    assert names(client, q="sim evening") == ["c-furtive"]  # every word, in any field
    assert names(client, q="broken") == ["e-broken"]  # an unreadable run is found by name
    assert names(client, q="nothing-like-this") == []


def test_sort(client: httpx.Client) -> None:
    assert names(client, sort="created") == [
        "b-follow", "a-direct", "d-auto", "c-furtive", "e-broken"]  # unreadable last
    assert names(client, sort="created", order="desc")[:4] == [
        "c-furtive", "d-auto", "a-direct", "b-follow"]
    assert names(client, sort="autonomy", order="desc")[0] == "d-auto"
    assert names(client, sort="corrections", order="desc")[0] == "d-auto"


def test_lowest_autonomy_first_lists_expert_only_runs_last(client: httpx.Client) -> None:
    """Expert-only runs have no autonomy (not 0 %): they follow every run a network drove."""
    assert names(client, sort="autonomy") == [
        "d-auto", "a-direct", "b-follow", "c-furtive", "e-broken"]
    assert names(client, sort="autonomy", order="desc")[:2] == ["d-auto", "a-direct"]


def test_bad_queries_are_422_with_a_reason(client: httpx.Client) -> None:
    for params in ({"sort": "colour"}, {"order": "up"}, {"autonomy_min": "101"},
                   {"q": "x" * 201}, {"expert": "maybe"}):
        r = client.get("/api/v1/runs", params=params)
        assert r.status_code == 422 and r.json()["detail"], params


def test_thumbnails(client: httpx.Client) -> None:
    r = client.get("/api/v1/runs/c-furtive/thumbnail")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    image = simplejpeg.decode_jpeg(r.content)
    assert image.shape == (47, 84, 3)
    with Run(SAMPLE / "sim-03-furtive-evening-expert.h5") as run:  # its middle frame, smaller
        frame = run.frame(len(run) // 2).astype(float)
    small = frame.reshape(47, 2, 84, 2, 3).mean(axis=(1, 3))
    assert np.abs(image.astype(float) - small).mean() < 12
    assert len(r.content) < 6000 and "max-age" in r.headers["cache-control"]
    again = client.get("/api/v1/runs/c-furtive/thumbnail")
    assert again.content == r.content  # the cached bytes
    small = client.get("/api/v1/runs/a-direct/thumbnail")  # 8x8 frames stay 8x8
    assert simplejpeg.decode_jpeg(small.content).shape == (8, 8, 3)
    assert client.get("/api/v1/runs/ghost/thumbnail").status_code == 404
    assert client.get("/api/v1/runs/e-broken/thumbnail").status_code == 422


def test_health_report_lists_an_unreadable_run_with_its_reason(client: httpx.Client) -> None:
    body = client.get("/api/v1/health-report").json()
    assert [u["run"] for u in body["unreadable"]] == ["e-broken"]
    assert body["unreadable"][0]["error"]
    assert {r["run"] for r in body["runs"]} == {"a-direct", "b-follow", "c-furtive", "d-auto"}
    r = client.get("/api/v1/health-report/e-broken")
    assert r.status_code == 422 and "e-broken" in r.json()["detail"]
    auto = next(r for r in body["runs"] if r["run"] == "d-auto")
    assert auto["corrections"] == 4 and auto["corrections_per_minute"] == pytest.approx(8.0)
