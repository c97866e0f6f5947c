"""Live drives through a real server: REST to start, stop and switch the mode, a WebSocket to
steer and watch. A takeover shows as a correction segment in the run; the behavioral mode is
recorded as switched; a second tab cannot steer; a steering tab that goes away ends the drive
and its run is valid; bad requests get reasons (the live Rerun view: test_rerun_live.py);
the DAgger step starts a real training job whose model can drive the next session.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import unquote

import httpx
import pytest
from websockets.sync.client import ClientConnection, connect

from multinet.modes import OperationMode
from multinet.runs import Run
from multinet.validate import validate
from tests.integration.conftest import (
    Server,
    make_workspace,
    start_server,
    stop_server,
    write_model,
)
from viewer.cli import main

MODEL = "multinet_test"  # untrained: outputs near 0.5 (the car barely moves, nothing to correct)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server of its own (viewers on): drives add runs the shared server's tests count."""
    workspace = make_workspace(tmp_path_factory.mktemp("live_workspace"))
    (workspace / "runs" / "broken.h5").unlink()  # the trainer refuses a workspace with it
    s = start_server(workspace)
    yield s
    stop_server(s.proc)


TOKENS: list[str] = []  # of the drives started, so a failed test leaves none running


@pytest.fixture
def api(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=30) as c:
        yield c
        if c.get("/drive").json()["state"] not in ("idle", "ended") and TOKENS:
            c.post("/drive/stop", json={"token": TOKENS[-1]})


def start(api: httpx.Client, **body: object) -> str:
    r = api.post("/drive", json=body)
    assert r.status_code == 201, r.text
    TOKENS.append(r.json()["token"])
    return TOKENS[-1]


def socket_to(server: Server, token: str | None = None) -> ClientConnection:
    url = server.url.replace("http://", "ws://") + "/api/v1/drive/ws"
    return connect(url + (f"?token={token}" if token else ""), open_timeout=30)


def messages(ws: ClientConnection, seconds: float) -> Iterator[dict]:
    """JSON messages for `seconds` (binary frames skipped)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            m = ws.recv(timeout=0.05)
        except TimeoutError:
            continue
        if isinstance(m, str):
            yield json.loads(m)


def wait_for(ws: ClientConnection, pred, seconds: float = 30, keep=None) -> dict:  # noqa: ANN001
    for m in messages(ws, seconds):
        if keep is not None:
            keep()
        if pred(m):
            return m
    raise AssertionError("the expected message did not come")


def send(ws: ClientConnection, **message: object) -> None:
    ws.send(json.dumps(message))


def run_file(server: Server, run_name: str) -> Path:
    return server.workspace / "runs" / Path(*run_name.split("--")).with_suffix(".h5")


def wait_ended(api: httpx.Client, seconds: float = 30) -> dict:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        s = api.get("/drive").json()
        if s["state"] == "ended" and (s["run_name"] or s["error"] or s["frames"] == 0):
            return s
        time.sleep(0.1)
    raise AssertionError(f"the drive did not end: {s}")


def test_take_over_switch_mode_stop_and_the_run_shows_it(server: Server, api: httpx.Client) -> None:
    token = start(api, model=MODEL, mode="direct", start_s=5.0)
    with socket_to(server, token) as ws:
        hello = json.loads(ws.recv())
        assert hello["role"] == "controller"
        tick = wait_for(ws, lambda m: m["type"] == "tick" and m["operation"] == "autonomous")
        assert len(tick["prediction"]) == 20 and tick["model"] == MODEL
        assert isinstance(ws.recv(timeout=5), bytes | str)  # the JPEG follows each tick
        seq = [0]

        def hold() -> None:
            seq[0] += 1
            send(ws, type="input", takeover=True, steer=0.35, motor=0.6, seq=seq[0])

        hold()
        first = wait_for(ws, lambda m: m["type"] == "tick" and m["operation"] == "correctional",
                         keep=hold)
        assert first["steer"] == 0.35  # (the takeover frame itself may be one the tab skipped)
        wait_for(ws, lambda m: m["type"] == "tick" and m["frame"] >= first["frame"] + 20,
                 keep=hold)
        send(ws, type="input", takeover=False, steer=0.5, motor=0.5, seq=seq[0] + 1)
        wait_for(ws, lambda m: m["type"] == "tick" and m["operation"] == "autonomous",
                 keep=lambda: send(ws, type="ping"))
        send(ws, type="mode", mode="furtive")
        wait_for(ws, lambda m: m["type"] == "tick" and m["behavioral"] == "furtive",
                 keep=lambda: send(ws, type="ping"))
        stopped = api.post("/drive/stop", json={"token": token})
        assert stopped.status_code == 200
        ended = wait_for(ws, lambda m: m["type"] == "ended")
    assert ended["run_name"] and ended["reason"] == "stopped from the page"
    assert ended["corrections"] >= 1 and ended["autonomy"] < 100
    detail = api.get(f"/runs/{ended['run_name']}").json()
    corr = [s for s in detail["operation_segments"] if s["mode"] == "correctional"]
    assert corr and corr[0]["stop"] - corr[0]["start"] >= 20
    assert [s["mode"] for s in detail["behavioral_segments"]] == ["direct", "furtive"]
    assert ended["run_name"] in {r["name"] for r in api.get("/runs").json()}
    path = run_file(server, ended["run_name"])
    assert validate(path) == []
    with Run(path) as run:
        assert int(run.operation[corr[0]["start"]]) == OperationMode.CORRECTIONAL
        assert run.attrs["takeovers"][0]["reason"] == "person took over"
        assert run.attrs["live"]["rate_hz"] > 0
        assert run.dataset("sim/pose").shape == (len(run), 3)


def test_one_tab_steers_the_others_watch(server: Server, api: httpx.Client) -> None:
    token = start(api, model=MODEL)
    assert api.post("/drive", json={"model": MODEL}).status_code == 409
    with socket_to(server, token) as steering, socket_to(server, token) as second, \
            socket_to(server) as watcher:
        assert json.loads(steering.recv())["role"] == "controller"
        for ws in (second, watcher):
            hello = json.loads(ws.recv())
            assert hello["role"] == "viewer" and hello["reason"]
            send(ws, type="input", takeover=True, steer=0.0, motor=1.0, seq=1)
            err = wait_for(ws, lambda m: m["type"] == "error")
            assert err["status"] == 409
            wait_for(ws, lambda m: m["type"] == "tick")  # it still sees the drive
        wrong = api.post("/drive/mode", json={"mode": "follow", "token": "nope"})
        assert wrong.status_code == 403 and "token" in wrong.json()["detail"]
        assert api.post("/drive/stop", json={"token": token}).status_code == 200


def test_a_steering_tab_that_goes_away_ends_the_drive_and_keeps_the_run(
        server: Server, api: httpx.Client) -> None:
    token = start(api, model=MODEL)
    ws = socket_to(server, token)
    assert json.loads(ws.recv())["role"] == "controller"
    wait_for(ws, lambda m: m["type"] == "tick" and m["frame"] >= 10)
    ws.close()  # the tab closes mid-drive
    status = wait_ended(api)
    assert "closed" in status["reason"] and status["frames"] >= 10
    assert validate(run_file(server, status["run_name"])) == []
    assert api.get("/health").status_code == 200
    # the drive can be restarted at once
    start(api, model=None, max_seconds=1)
    status = wait_ended(api)
    assert status["reason"] == "time limit" and status["autonomy"] is None  # a person drove
    with Run(run_file(server, status["run_name"])) as run:
        assert set(run.operation.tolist()) == {OperationMode.EXPERT}


def test_bad_requests_get_reasons(api: httpx.Client) -> None:
    r = api.post("/drive", json={"model": "no-such-model"})
    assert r.status_code == 404 and "no-such-model" in r.json()["detail"]
    r = api.post("/drive", json={"model": MODEL, "mode": "reverse"})
    assert r.status_code == 422
    r = api.post("/drive", json={"model": MODEL, "condition": "blizzard"})
    assert r.status_code == 422 and "blizzard" in r.json()["detail"]
    r = api.post("/drive/retrain", json={"model": "no-such-model"})
    assert r.status_code == 404


def listening_ports(pid: int) -> set[int]:
    """Ports the server process listens on (psutil: the kernel's table, not our bookkeeping)."""
    import psutil

    proc = psutil.Process(pid)
    return {c.laddr.port for c in proc.net_connections("inet") if c.status == psutil.CONN_LISTEN}


def test_a_drive_nobody_watches_ends_and_closes_its_listeners(
        server: Server, api: httpx.Client) -> None:
    deadline = time.monotonic() + 60
    while "starting" in (api.get("/views").json()[v]["reason"] for v in ("rerun", "viser")):
        assert time.monotonic() < deadline, "the viewers did not start"
        time.sleep(0.2)
    before = listening_ports(server.proc.pid)
    # started over REST, and the page never connects: it ends after unattended_s, not 600 s
    start(api, model=MODEL, unattended_s=2.0)
    assert api.get("/drive").json()["state"] in ("starting", "driving")
    deadline = time.monotonic() + 10
    while not (rerun_url := api.get("/drive").json().get("rerun_url")):
        assert time.monotonic() < deadline, "the drive has no live Rerun stream"
        time.sleep(0.05)
    # the live Rerun stream is a route of the API's own port: the drive opens no listener
    assert listening_ports(server.proc.pid) == before
    status = wait_ended(api, 20)
    assert status["reason"] == "nobody steered or watched it for 2 s", status
    assert 0 < status["seconds"] < 600  # ended by the unattended rule, not the 600 s limit
    with Run(run_file(server, status["run_name"])) as run:
        assert run.attrs["live"]["reason"] == status["reason"]
    assert listening_ports(server.proc.pid) == before
    deadline = time.monotonic() + 10  # the drive's stream ends with it: its URL is gone
    stream = unquote(rerun_url.split("url=", 1)[1])  # the page's viewer page names the stream
    while api.get(stream.removeprefix("/api/v1")).status_code != 404:
        assert time.monotonic() < deadline, rerun_url
        time.sleep(0.1)
    # a tab that only watches keeps it going; when it leaves, the drive ends the same way
    start(api, model=MODEL, unattended_s=1.0)
    with socket_to(server) as watcher:
        assert json.loads(watcher.recv())["role"] == "viewer"
        tick = wait_for(watcher, lambda m: m["type"] == "tick" and m["frame"] >= 75)  # 2.5 s
        assert api.get("/drive").json()["state"] == "driving", tick
    status = wait_ended(api, 20)
    assert status["reason"] == "nobody steered or watched it for 1 s"
    assert status["seconds"] >= 2.5


def test_selecting_a_run_while_driving_leaves_the_live_view_alone(
        server: Server, api: httpx.Client) -> None:
    """Issue 19.10: a selection removed the live car; viser then logged "Cannot assign to
    'position' on a removed BoxHandle" 30 times a second and the live view stopped."""
    deadline = time.monotonic() + 60
    while api.get("/views").json()["viser"]["reason"] == "starting":
        assert time.monotonic() < deadline, "viser did not start"
        time.sleep(0.2)
    token = start(api, model=MODEL, start_s=5.0)
    with socket_to(server, token) as ws:
        keep = lambda: send(ws, type="ping")  # noqa: E731
        wait_for(ws, lambda m: m["type"] == "tick" and m["frame"] >= 10, keep=keep)
        for frame in (0, 30, 60):  # the page scrubbing a recorded run
            r = api.post("/views/select", json={"run": "expert", "frame": frame,
                                                "models": [MODEL]})
            assert r.status_code == 200, r.text
        first = wait_for(ws, lambda m: m["type"] == "tick", keep=keep)["frame"]
        wait_for(ws, lambda m: m["type"] == "tick" and m["frame"] >= first + 30, keep=keep)
        assert "live drive" in api.get("/views").json()["viser"]["reason"]
        assert api.post("/drive/stop", json={"token": token}).status_code == 200
    deadline = time.monotonic() + 20
    while (viser := api.get("/views").json()["viser"])["reason"] is not None:
        assert time.monotonic() < deadline, viser  # the selection is shown once it ends
        time.sleep(0.1)
    log = server.output()
    assert "Cannot assign" not in log and "BoxHandle" not in log, log[-2000:]


def test_cli_drive_refuses_an_unknown_model(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    (tmp_path / "models").mkdir()
    write_model(tmp_path / "models")
    assert main(["drive", str(tmp_path), "--model", "nope", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "no model named 'nope'" in err and MODEL in err and "\n" == err[-1]
    assert main(["drive", str(tmp_path), "--mode", "sideways"]) == 2


@pytest.mark.slow
def test_dagger_step_trains_on_the_corrections_and_the_new_model_drives(
        server: Server, api: httpx.Client) -> None:
    if not any(s for s in api.get("/runs").json() if s["name"].startswith("live--")
               and s["corrections"]):
        test_take_over_switch_mode_stop_and_the_run_shows_it(server, api)
    r = api.post("/drive/retrain", json={"model": MODEL, "epochs": 1, "moments_per_epoch": 16})
    assert r.status_code == 201, r.text
    answer = r.json()
    assert answer["model"] == f"{MODEL}-live1" and answer["added_moments"] > 0
    manifest = json.loads((server.workspace / answer["manifest"]).read_text())
    assert manifest["added"] and set(manifest["added"]) <= set(manifest["runs"])
    deadline = time.monotonic() + 240
    while (job := api.get(f"/jobs/{answer['job']['id']}").json())["state"] not in (
            "succeeded", "failed", "cancelled"):
        assert time.monotonic() < deadline, "the retraining took too long"
        time.sleep(1)
    assert job["state"] == "succeeded", job.get("log_tail")
    again = api.post("/drive/retrain", json={"model": MODEL, "name": answer["model"]})
    assert again.status_code == 409
    start(api, model=answer["model"], max_seconds=1)
    status = wait_ended(api)
    assert status["model"] == answer["model"] and status["frames"] == 30 and not status["error"]
