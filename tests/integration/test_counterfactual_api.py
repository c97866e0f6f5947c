"""Counterfactual modes and mode sensitivity through a real server (viewer/routers/counterfactual).

One server (no Rerun, no viser) over a workspace with an untrained MultiNet, an untrained MTL
group, and the mode-blind MultiNet (its conv2 weights on the mode one-hot are zero).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.integration.conftest import Server, start_server, stop_server, write_model, write_run
from tests.mode_blind import write_mode_blind
from viewer.palette import BEHAVIORAL

N = 45  # direct 0-14, follow 15-29, furtive 30-44 (write_run's thirds)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("counterfactual")
    for sub in ("runs", "models", "results"):
        (root / sub).mkdir()
    write_run(root / "runs" / "thirds.h5", n=N)
    write_model(root / "models", "mn")
    write_model(root / "models", "mtl", kind="mtl")
    write_mode_blind(root / "models", "blind")
    return root


@pytest.fixture(scope="module")
def api(workspace: Path) -> Iterator[httpx.Client]:
    server: Server = start_server(workspace, "--no-rerun", "--no-viser")
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60) as c:
            yield c
    finally:
        stop_server(server.proc)


def _ready(api: httpx.Client, url: str, params: dict, timeout: float = 300) -> httpx.Response:
    first = api.get(url, params=params)
    r = first
    deadline = time.monotonic() + timeout
    while r.status_code == 202:
        body = r.json()
        assert body["status"] == "computing" and 0 <= body["progress"] <= 1
        assert time.monotonic() < deadline, f"{url} still computing: {r.text}"
        time.sleep(0.1)
        r = api.get(url, params=params)
    return r


def test_mode_blind_model_has_zero_sensitivity_and_says_it_ignores_the_mode(
        api: httpx.Client) -> None:
    first = api.get("/runs/thirds/sensitivity", params={"model": "blind"})
    assert first.status_code == 202, first.text  # computed off the request path
    r = _ready(api, "/runs/thirds/sensitivity", {"model": "blind"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["frames"] == N and body["modes"] == ["direct", "follow", "furtive"]
    assert body["max_m"] == [0.0] * N
    assert all(v == [0.0] * N for v in body["pair_m"].values())
    assert body["changes_nothing"] == [True] * N
    assert body["summary"]["ignores_mode"] is True
    assert body["summary"]["changes_nothing"] == 1.0
    s = api.get("/runs/thirds/sensitivity/summary", params={"model": "blind"}).json()
    assert s["ignores_mode"] is True and s["moments"] == N - 1


def test_a_multinet_that_hears_the_mode_has_sensitivity(api: httpx.Client) -> None:
    r = _ready(api, "/runs/thirds/sensitivity", {"model": "mn"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert max(body["max_m"]) > 0 and body["summary"]["ignores_mode"] is False
    assert set(body["summary"]["median_m"]) == {"direct-follow", "direct-furtive",
                                                "follow-furtive"}
    for i, m in enumerate(body["max_m"]):  # the lane's value is its largest pair
        assert m == pytest.approx(max(v[i] for v in body["pair_m"].values()), abs=1e-6)


@pytest.mark.parametrize("model", ["mn", "mtl"])
def test_paths_at_a_frame_in_each_modes_colour_recorded_marked(api: httpx.Client,
                                                               model: str) -> None:
    for frame, recorded in ((5, "direct"), (20, "follow"), (40, "furtive")):
        r = api.get(f"/runs/thirds/counterfactuals/{frame}", params={"model": model})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["recorded"] == recorded and list(body["paths"]) == body["modes"]
        for mode, p in body["paths"].items():
            assert p["color"] == BEHAVIORAL[mode]
            assert p["recorded"] is (mode == recorded)
            assert len(p["path"]) == 11 and len(p["pixels"]) == 11 and len(p["steer"]) == 10
        # the recorded mode's counterfactual is the model's one prediction at that frame
        plain = api.get(f"/runs/thirds/predictions/{frame}", params={"model": model}).json()
        np.testing.assert_allclose(body["paths"][recorded]["steer"], plain["steer"], atol=1e-5)
        np.testing.assert_allclose(body["paths"][recorded]["motor"], plain["motor"], atol=1e-5)
        ends = [np.array(p["path"][10]) for p in body["paths"].values()]
        largest = max(np.linalg.norm(a - b) for i, a in enumerate(ends) for b in ends[i + 1:])
        assert body["sensitivity_m"] == pytest.approx(largest, abs=1e-5)


def test_a_frame_range_matches_single_frames(api: httpx.Client) -> None:
    r = _ready(api, "/runs/thirds/counterfactuals", {"model": "mtl", "start": 12, "stop": 17})
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["start"], body["stop"], len(body["moments"])) == (12, 17, 5)
    assert [m["recorded"] for m in body["moments"]] == ["direct"] * 3 + ["follow"] * 2
    one = api.get("/runs/thirds/counterfactuals/14", params={"model": "mtl"}).json()
    for mode in body["modes"]:
        np.testing.assert_allclose(body["moments"][2]["paths"][mode]["path"],
                                   one["paths"][mode]["path"], atol=1e-5)


def test_bad_requests(api: httpx.Client) -> None:
    for frame in (N, -1, 10**6):
        r = api.get(f"/runs/thirds/counterfactuals/{frame}", params={"model": "mn"})
        assert r.status_code == 422 and "out of range" in r.json()["detail"], r.text
    r = api.get("/runs/thirds/counterfactuals/3", params={"model": "nope"})
    assert r.status_code == 404 and "nope" in r.json()["detail"]
    r = api.get("/runs/thirds/sensitivity", params={"model": "nope"})
    assert r.status_code == 404
    assert api.get("/runs/nope/sensitivity", params={"model": "mn"}).status_code == 404
    for params in ({"start": 10, "stop": 10}, {"start": 0, "stop": N + 1},
                   {"start": N}, {"start": 0, "stop": 400}):
        r = api.get("/runs/thirds/counterfactuals", params={"model": "mn", **params})
        assert r.status_code == 422, (params, r.text)
    assert api.get("/runs/thirds/sensitivity").status_code == 422  # no model named


def test_one_model_over_the_runs(api: httpx.Client) -> None:
    r = _ready(api, "/models/blind/sensitivity", {})
    assert r.status_code == 200, r.text
    body = r.json()
    assert list(body["runs"]) == ["thirds"] and body["skipped"] == {}
    assert body["runs"]["thirds"]["ignores_mode"] is True and body["all"]["ignores_mode"] is True
    assert body["all"]["moments"] == N - 1
    mn = _ready(api, "/models/mn/sensitivity", {"runs": "thirds"}).json()
    assert mn["all"]["median_max_m"] == mn["runs"]["thirds"]["median_max_m"] > 0
    assert api.get("/models/mn/sensitivity", params={"runs": "nope"}).status_code == 404
    assert api.get("/models/nope/sensitivity").status_code == 404
