"""Live and replay are one Rerun view: a live drive's recording, read back, has the entities of
an export of the run it recorded, with the same meaning; it is served by the API's own port as a
stream that ends, with nothing left listening, when the drive ends; and an export places every
model's value where the API's predictions say it belongs (t + (k+1)*stride)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import psutil
import pytest

from multinet.moments import target_frames
from multinet.runs import Run
from tests.integration.conftest import Server, make_workspace, start_server, stop_server
from tests.integration.test_rerun_view import read_back, verify
from viewer.rerun_view import export_rrd

MODEL = "multinet_test"


def entities(path: Path) -> set[str]:
    import rerun as rr

    return {chunk.entity_path for chunk in rr.chunk.RrdReader(path).stream()}


def test_the_live_recording_has_the_entities_and_meaning_of_a_replay(tmp_path: Path) -> None:
    from multinet.sim import ConstantPolicy
    from viewer.live_drive import LiveConfig, LiveSession
    from viewer.live_views import LiveViews

    session = LiveSession(LiveConfig(model="const", start_s=5.0, max_seconds=1.5),
                          ConstantPolicy(0.45, 0.6), tmp_path / "live.h5", name="live")
    views = LiveViews(session, rerun_file=tmp_path / "live.rrd")
    session.start()
    views.start()
    assert session.wait(60) and session.run_path is not None
    views.stop()
    live = tmp_path / "live.rrd"
    assert verify(live).returncode == 0, verify(live).stderr
    with Run(session.run_path) as run:
        n, steer = len(run), np.asarray(run.steer)
    replay = export_rrd(session.run_path, tmp_path / "replay.rrd",
                        predictions={"const": np.full((n, 20), 0.45)})
    assert entities(live) == entities(replay)
    assert "/camera/left/path/ground_truth" in entities(live)
    data = read_back(live)
    frames = data["/camera/left"]["frame"]
    assert len(frames) >= 10 and frames == sorted(frames) and len(frames) == views.published
    gt = data["/steer/ground_truth"]  # the actuated value, as the run file records it
    np.testing.assert_allclose([v[0] for v in gt["Scalars:scalars"]], steer[gt["frame"]],
                               atol=1e-6)
    pred = data["/steer/const"]  # the first predicted value, one stride after its moment
    assert set(pred["frame"]) <= {f + 1 for f in frames}
    np.testing.assert_allclose([v[0] for v in pred["Scalars:scalars"]], 0.45)
    assert data["/camera/left/path/const"]["frame"][0] == frames[0]
    assert data["/modes/operation"]["frame"][0] == frames[0]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    workspace = make_workspace(tmp_path_factory.mktemp("rerun_live"))
    (workspace / "runs" / "broken.h5").unlink()
    s = start_server(workspace)
    yield s
    stop_server(s.proc)


@pytest.fixture
def api(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=30) as c:
        deadline = time.monotonic() + 60
        while "starting" in (c.get("/views").json()[v]["reason"] for v in ("rerun", "viser")):
            assert time.monotonic() < deadline, "the viewers did not start"
            time.sleep(0.1)
        yield c


def listening(pid: int) -> set[tuple[str, int]]:
    procs = [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]
    return {(c.laddr.ip, c.laddr.port) for p in procs for c in p.net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN}


@pytest.mark.slow
def test_a_drive_streams_over_the_api_port_and_leaves_no_listener(server: Server,
                                                                  api: httpx.Client) -> None:
    before = listening(server.proc.pid)
    api_port = int(server.url.rsplit(":", 1)[1])
    assert ("127.0.0.1", api_port) in before
    r = api.post("/drive", json={"model": MODEL, "max_seconds": 2.0, "start_s": 5.0})
    assert r.status_code == 201, r.text
    deadline = time.monotonic() + 60
    while not (status := api.get("/drive").json()).get("rerun_url"):
        assert time.monotonic() < deadline, f"no live Rerun stream: {status}"
        time.sleep(0.1)
    page = status["rerun_url"]
    assert page.startswith("/rerun/?url=%2Fapi%2Fv1%2Frerun%2Flive%2F")
    stream = httpx.URL(server.url).join(httpx.QueryParams(page.split("?", 1)[1])["url"])
    assert listening(server.proc.pid) == before, "a live drive opens no port of its own"
    evil = httpx.get(stream, headers={"Host": "evil.example"}, timeout=10)
    assert evil.status_code in (400, 403)
    got = bytearray()
    with httpx.stream("GET", stream, timeout=60) as live:  # ends when the drive ends
        assert live.status_code == 200
        for chunk in live.iter_bytes():
            got += chunk
    assert got[:4] == b"RRF2", bytes(got[:8])  # an .rrd stream from its header on
    ended = api.get("/drive").json()
    assert ended["state"] == "ended", ended
    assert httpx.get(stream, timeout=10).status_code == 404  # closed with the drive
    assert listening(server.proc.pid) == before


def _ready_predictions(api: httpx.Client, run: str, model: str) -> dict:
    deadline = time.monotonic() + 120
    while (r := api.get(f"/runs/{run}/predictions", params={"model": model})).status_code == 202:
        assert time.monotonic() < deadline, f"predictions of {model} never came"
        time.sleep(0.2)
    assert r.status_code == 200, r.text
    return r.json()


@pytest.mark.slow
def test_an_export_places_each_model_where_the_api_says(server: Server, api: httpx.Client,
                                                        tmp_path: Path) -> None:
    models = [m["name"] for m in api.get("/models").json()]
    assert len(models) >= 2
    r = api.post("/recordings", json={"run": "expert", "models": models})
    assert r.status_code in (201, 202), r.text
    job = r.json()["job"] if "job" in r.json() else r.json()
    deadline = time.monotonic() + 180
    while (j := api.get(f"/jobs/{job['id']}").json())["state"] not in ("succeeded", "failed"):
        assert time.monotonic() < deadline, "the export took too long"
        time.sleep(0.3)
    assert j["state"] == "succeeded", j.get("log_tail")
    out = tmp_path / "expert.rrd"
    out.write_bytes(api.get("/recordings/expert.rrd").content)
    data = read_back(out)
    for model in models:
        p = _ready_predictions(api, "expert", model)
        values = np.asarray([np.nan if v is None else v for row in p["values"]
                             for v in (row if row is not None else [None] * 20)],
                            dtype=np.float64).reshape(len(p["values"]), 20)
        stride = int(p.get("stride", 1))
        moments = np.flatnonzero(np.isfinite(values).all(axis=1))
        offsets = p.get("offsets") or list(target_frames(0, stride))
        at = moments + offsets[0]  # prediction k=0 of moment t belongs to t + offsets[0]
        keep = at < len(values)
        series = data[f"/steer/{model}"]
        assert series["frame"] == at[keep].tolist()
        np.testing.assert_allclose([v[0] for v in series["Scalars:scalars"]],
                                   values[moments[keep], 0], atol=1e-5)
        motor = data[f"/motor/{model}"]
        np.testing.assert_allclose([v[0] for v in motor["Scalars:scalars"]],
                                   values[moments[keep], 10], atol=1e-5)
