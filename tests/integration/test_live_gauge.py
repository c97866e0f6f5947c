"""The live drive's disagreement gauge through a real server: with a second model chosen, every
tick carries the core's disagreement of the two models and the cue; a takeover during the cue is
counted as prompted in the drive's status and in the run it writes; bad gauge settings get 4xx."""

from __future__ import annotations

import json
from collections.abc import Iterator

import httpx
import pytest

from multinet.runs import Run
from tests.integration.conftest import Server, make_workspace, start_server, stop_server
from tests.integration.test_live_drive import run_file, send, socket_to, wait_ended, wait_for

MODEL, SECOND = "multinet_test", "mtl_test"  # untrained, differently: they disagree a little


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    workspace = make_workspace(tmp_path_factory.mktemp("gauge_workspace"))
    s = start_server(workspace, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


@pytest.fixture
def api(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60) as c:
        yield c


def test_gauge_values_arrive_and_a_takeover_on_the_cue_is_counted(server, api) -> None:
    r = api.post("/drive", json={"model": MODEL, "second_model": SECOND, "cue_threshold": 1e-12,
                                 "cue_window_s": 1.5, "mode": "direct", "start_s": 5.0})
    assert r.status_code == 201, r.text
    token = r.json()["token"]
    with socket_to(server, token) as ws:
        assert json.loads(ws.recv())["role"] == "controller"
        tick = wait_for(ws, lambda m: m["type"] == "tick" and m["disagreement"] is not None,
                        keep=lambda: send(ws, type="ping"))
        assert tick["disagreement"] > 0 and tick["cue"] is True  # above the tiny threshold
        status = wait_for(ws, lambda m: m["type"] == "status" and m["disagreement"] is not None,
                          keep=lambda: send(ws, type="ping"))
        assert status["second_model"] == SECOND and status["cue"]["on"] is True
        assert status["cue"]["cues"] >= 1 and status["cue"]["first_cue_frame"] is not None
        seq = [0]

        def hold() -> None:
            seq[0] += 1
            send(ws, type="input", takeover=True, steer=0.4, motor=0.6, seq=seq[0])

        hold()
        wait_for(ws, lambda m: m["type"] == "tick" and m["operation"] == "correctional",
                 keep=hold)
        assert api.post("/drive/stop", json={"token": token}).status_code == 200
        ended = wait_for(ws, lambda m: m["type"] == "ended")
    assert ended["cue"]["prompted_takeovers"] == 1 and ended["cue"]["unprompted_takeovers"] == 0
    with Run(run_file(server, ended["run_name"])) as run:
        live = run.attrs["live"]
        assert live["second_model"] == SECOND
        assert live["cue"]["prompted_takeovers"] == 1
        assert live["cue"]["prompted_frames"] == [run.attrs["takeovers"][0]["frame"]]


def test_a_drive_without_a_second_model_has_no_gauge(server, api) -> None:
    r = api.post("/drive", json={"model": MODEL, "max_seconds": 1})
    assert r.status_code == 201, r.text
    status = wait_ended(api)
    assert status["second_model"] is None and "cue" not in status


@pytest.mark.parametrize(("body", "status", "reason"), [
    ({"model": MODEL, "second_model": "nope"}, 404, "nope"),
    ({"model": MODEL, "second_model": MODEL}, 422, "another model"),
    ({"model": None, "second_model": SECOND}, 422, "choose a model to drive"),
    ({"model": MODEL, "cue_threshold": 0.01}, 422, "second"),
    ({"model": MODEL, "second_model": SECOND, "cue_threshold": -1}, 422, "cue_threshold"),
])
def test_bad_gauge_settings_get_reasons(api, body, status, reason) -> None:
    r = api.post("/drive", json=body)
    assert r.status_code == status, r.text
    assert reason in r.json()["detail"]
