"""Saliency per mode and the correct-next queue through a real server: a left-only network's right
images are zero, the maps are cached, the queue is ranked by the prediction path's disagreement,
a moment marked reviewed leaves it (stored in the labels sidecar) and undo brings it back."""

from __future__ import annotations

import base64
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import torch

from multinet.checkpoints import save_checkpoint
from multinet.labels import load_labels
from multinet.nets import NetConfig, build_net
from multinet.predict import disagreement
from multinet.runs import Run
from tests.integration.conftest import make_workspace, start_server, stop_server

RUN = "expert"
MODELS = "multinet_test,mtl_test"


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[httpx.Client, Path]]:
    ws = make_workspace(tmp_path_factory.mktemp("queue_ws"))
    torch.manual_seed(1)
    net = build_net(NetConfig())
    with torch.no_grad():  # reads only the left camera: channels 3-5 and 9-11 are the right's
        net.conv1.conv.weight[:, 3:6] = 0
        net.conv1.conv.weight[:, 9:12] = 0
    save_checkpoint(ws / "models" / "left-only.safetensors", net,
                    {"kind": "multinet", "modes": ["direct", "follow", "furtive"], "epoch": 1})
    server = start_server(ws, "--no-rerun", "--no-viser")
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=120) as api:
            yield api, ws
    finally:
        stop_server(server.proc)


def _ready(api: httpx.Client, url: str, params: dict, timeout: float = 120) -> httpx.Response:
    deadline = time.monotonic() + timeout
    while (r := api.get(url, params=params)).status_code == 202:
        assert time.monotonic() < deadline, r.text
        time.sleep(0.1)
    return r


def _pixels(m: dict, body: dict) -> np.ndarray:
    return np.stack([np.frombuffer(base64.b64decode(p), np.uint8).reshape(
        body["height"], body["width"]) for p in m["pixels"]])


def test_saliency_of_a_left_only_network_is_zero_on_the_right_images(served) -> None:
    api, _ = served
    r = api.get(f"/runs/{RUN}/saliency/40", params={"model": "left-only"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["method"] == "gradient x input"
    assert body["images"] == ["left t-1", "right t-1", "left t", "right t"]
    assert body["recorded_mode"] == "follow"  # frames 30-59 of the test run
    assert {(m["mode"], m["output"]) for m in body["maps"]} == {
        (mode, out) for mode in ("direct", "follow", "furtive") for out in ("steer", "motor")}
    for m in body["maps"]:
        heat = _pixels(m, body)
        assert heat.shape == (4, 94, 168)
        assert heat[[1, 3]].max() == 0 and m["shares"][1] == m["shares"][3] == 0
        assert heat[[0, 2]].max() == 255 and m["scale"] > 0
    again = api.get(f"/runs/{RUN}/saliency/40", params={"model": "left-only"}).json()
    assert again["maps"] == body["maps"]  # the cache answers the same maps


def test_saliency_per_mode_differs_and_can_be_asked_for_one(served) -> None:
    api, _ = served
    r = api.get(f"/runs/{RUN}/saliency/40",
                params={"model": "multinet_test", "modes": "direct,furtive", "outputs": "steer"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert [(m["mode"], m["output"]) for m in body["maps"]] == [("direct", "steer"),
                                                                ("furtive", "steer")]
    a, b = (_pixels(m, body) for m in body["maps"])
    assert (a != b).any()
    r = api.get(f"/runs/{RUN}/saliency/40", params={"model": "mtl_test"})
    assert r.status_code == 200 and len(r.json()["maps"]) == 6


@pytest.mark.parametrize(("params", "status", "reason"), [
    ({"model": "nope"}, 404, "no model named"),
    ({"model": "multinet_test", "modes": "sideways"}, 422, "sideways"),
    ({"model": "multinet_test", "outputs": "brake"}, 422, "brake"),
])
def test_saliency_refuses_bad_requests(served, params, status, reason) -> None:
    api, _ = served
    r = api.get(f"/runs/{RUN}/saliency/40", params=params)
    assert r.status_code == status and reason in r.json()["detail"]
    assert api.get(f"/runs/{RUN}/saliency/900", params={"model": "multinet_test"}
                   ).status_code == 404


def test_the_queue_is_ranked_by_disagreement_and_a_reviewed_moment_leaves_it(served) -> None:
    api, ws = served
    url = f"/runs/{RUN}/review-queue"
    r = _ready(api, url, {"models": MODELS, "limit": 200})
    assert r.status_code == 200, r.text
    queue = r.json()
    entries = queue["entries"]
    assert queue["by"] == "disagreement" and queue["total"] == len(entries) >= 3
    scores = [e["score"] for e in entries]
    assert scores == sorted(scores, reverse=True)
    # the scores are the prediction path's disagreement of the two models' predictions
    values = {m: np.array(_ready(api, f"/runs/{RUN}/predictions", {"model": m}).json()["values"])
              for m in MODELS.split(",")}
    d = disagreement(values["multinet_test"], values["mtl_test"])
    for e in entries:
        assert e["score"] == pytest.approx(d[e["frame"]], rel=0.01)  # values: 6 digits
        assert e["disagreement"] == pytest.approx(e["score"])
        assert set(e["errors"]) == {"multinet_test", "mtl_test"}
    page = _ready(api, url, {"models": MODELS, "offset": 1, "limit": 2}).json()
    assert [e["frame"] for e in page["entries"]] == [e["frame"] for e in entries[1:3]]

    top = entries[0]["frame"]
    version = api.get(f"/runs/{RUN}/labels").json()["version"]
    r = api.post(f"/runs/{RUN}/labels/reviews",
                 json={"start": top, "stop": top + 1, "version": version})
    assert r.status_code == 200, r.text
    assert r.json()["reviewed"] == [{"start": top, "stop": top + 1}]
    assert r.json()["version"] == version + 1
    with Run(ws / "runs" / f"{RUN}.h5") as run:  # stored in the sidecar
        assert load_labels(run).reviewed()[top]
    after = _ready(api, url, {"models": MODELS, "limit": 200}).json()
    assert [e["frame"] for e in after["entries"]] == [e["frame"] for e in entries[1:]]
    assert after["reviewed"] == 1
    assert api.get(f"/runs/{RUN}/labels").json()["version"] == version + 1  # still readable

    stale = api.post(f"/runs/{RUN}/labels/reviews",
                     json={"start": 0, "stop": 1, "version": version})
    assert stale.status_code == 409
    r = api.post(f"/runs/{RUN}/labels/undo", json={"version": version + 1})
    assert r.status_code == 200, r.text
    back = _ready(api, url, {"models": MODELS, "limit": 200}).json()
    assert back["entries"] == entries and back["reviewed"] == 0


def test_the_queue_by_error_and_its_refusals(served) -> None:
    api, _ = served
    url = f"/runs/{RUN}/review-queue"
    r = _ready(api, url, {"models": "multinet_test", "by": "error"})
    assert r.status_code == 200, r.text
    entries = r.json()["entries"]
    assert entries and all(e["disagreement"] is None for e in entries)
    assert [e["score"] for e in entries] == [e["errors"]["multinet_test"] for e in entries]
    r = _ready(api, url, {"models": "multinet_test"})
    assert r.status_code == 422 and "two models" in r.json()["detail"]
    assert api.get(url, params={"models": "nope,mtl_test"}).status_code == 404
    assert api.post(f"/runs/{RUN}/labels/reviews", json={"start": 5, "stop": 500, "version": 0}
                    ).status_code in (409, 422)
