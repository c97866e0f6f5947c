"""Progressive predictions and the int8 engine through a real server on the sample workspace.

- a window (start, stop) is predicted first: its frames arrive in a 202 while most of the run
  is still to do, and they are the values the finished run holds;
- the sample MultiNet passes its int8 gate and its model card says int8 predicts; with a gate
  it cannot meet (--int8-max-abs 0) the card says fp32 predicts, and why.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.integration.conftest import start_server, stop_server
from viewer.workspace import sample_data_dir

pytest.importorskip("onnxruntime")
SAMPLE = sample_data_dir()
RUN = "sim-05-follow-then-direct-evening-expert"
MODEL = "multinet-sample"


@pytest.fixture(scope="module")
def sample_ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not any((SAMPLE / "runs").glob("*.h5")):
        pytest.skip("no sample runs")
    ws = tmp_path_factory.mktemp("progressive") / "ws"
    shutil.copytree(SAMPLE / "runs", ws / "runs")
    (ws / "models").mkdir()
    shutil.copy(SAMPLE / "models" / f"{MODEL}.safetensors", ws / "models")
    return ws


def _engine(api: httpx.Client, timeout: float) -> dict:
    """The model card's engine once its gate ran (not "being checked" / "not checked yet")."""
    deadline = time.monotonic() + timeout
    while True:
        engine = api.get(f"/models/{MODEL}").json()["engine"]
        if engine["gate"] is not None:
            return engine
        assert time.monotonic() < deadline, engine
        time.sleep(1)


@pytest.mark.slow
def test_a_window_comes_first_and_the_sample_multinet_predicts_in_int8(sample_ws: Path) -> None:
    server = start_server(sample_ws, "--no-rerun", "--no-viser", int8=True)
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60) as api:
            assert api.get(f"/models/{MODEL}").json()["engine"]["path"] == "fp32"  # not checked
            window = {"model": MODEL, "start": 600, "stop": 660}
            first = None
            deadline = time.monotonic() + 120
            while (r := api.get(f"/runs/{RUN}/predictions", params=window)).status_code == 202:
                body = r.json()
                assert body["window"]["start"] == 600 and body["window"]["stop"] == 660
                done = [v is not None for v in body["window"]["values"]]
                if all(done):
                    first = body
                    break
                assert time.monotonic() < deadline, body
                time.sleep(0.1)
            assert first is not None, "the run was done before its window came back"
            assert first["progress"] < 0.5  # the window, not the run from frame 0
            assert first["window"]["offsets"] == list(range(1, 11))
            while (r := api.get(f"/runs/{RUN}/predictions", params={"model": MODEL})
                   ).status_code == 202:
                time.sleep(0.2)
            assert r.status_code == 200, r.text
            whole = np.array(r.json()["values"][600:660], dtype=np.float64)
            np.testing.assert_allclose(np.array(first["window"]["values"]), whole, atol=1e-6)
            bad = api.get(f"/runs/{RUN}/predictions", params={**window, "start": 700})
            assert bad.status_code == 422 and "start < stop" in bad.json()["detail"]
            engine = _engine(api, 600)
            assert engine["path"] == "int8", engine["reason"]
            assert engine["reason"].startswith("int8 predicts as fp32 does")
            assert engine["gate"]["passed"] and engine["gate"]["within_share"] >= 0.99
    finally:
        stop_server(server.proc)


@pytest.mark.slow
def test_a_gate_the_model_cannot_meet_falls_back_to_fp32_with_its_reason(sample_ws: Path
                                                                         ) -> None:
    server = start_server(sample_ws, "--no-rerun", "--no-viser", "--int8-max-abs", "0",
                          int8=True)
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60) as api:
            r = api.get(f"/runs/{RUN}/predictions", params={"model": MODEL})
            assert r.status_code in (200, 202)  # asking starts the gate
            engine = _engine(api, 600)
            assert engine["path"] == "fp32"
            assert engine["reason"].startswith("int8 is off, fp32 predicts:")
            assert "moved by more than 0" in engine["reason"]
            assert not engine["gate"]["passed"] and engine["gate"]["max_abs"] > 0
            listed = {m["name"]: m for m in api.get("/models").json()}
            assert listed[MODEL]["engine"]["path"] == "fp32"
    finally:
        stop_server(server.proc)
