"""Compare's numbers are evaluate's: `GET /runs/{run}/scores` per mode against
`multinet-view evaluate` on the same run, the sample models and the validation split, to 1e-6."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import start_server, stop_server
from viewer.cli import main

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"
RUN = "sim-02-follow-day-wet-expert"
MODELS = ("multinet-sample", "mtl-sample")


@pytest.mark.slow
def test_scores_equal_evaluate_on_the_validation_split(tmp_path: Path) -> None:
    ws = tmp_path / "ws"
    (ws / "runs").mkdir(parents=True)
    shutil.copy(SAMPLE / "runs" / f"{RUN}.h5", ws / "runs")
    shutil.copy(SAMPLE / "runs" / "sim-07-direct-day-autonomous.h5", ws / "runs")  # not scored
    shutil.copytree(SAMPLE / "models", ws / "models")
    # fp32 (--no-int8): evaluate is PyTorch fp32; an int8 engine agrees only within its gate
    server = start_server(ws, "--no-rerun", "--no-viser", "--no-int8")
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60) as api:
            # relabel parts of the validation stretch, so every mode has validation moments
            version = 0
            for start, stop, mode in ((640, 700, "furtive"), (780, 840, "direct")):
                r = api.post(f"/runs/{RUN}/labels/edits",
                             json={"start": start, "stop": stop, "mode": mode, "version": version})
                assert r.status_code == 200, r.text
                version = r.json()["version"]
            deadline = time.monotonic() + 300
            while (r := api.get(f"/runs/{RUN}/scores",
                                params={"models": ",".join(MODELS)})).status_code == 202:
                assert time.monotonic() < deadline, r.text
                assert set(r.json()["progress"]) == set(MODELS)
                time.sleep(0.2)
            assert r.status_code == 200, r.text
            scores = r.json()
    finally:
        stop_server(server.proc)
    assert main(["evaluate", str(ws), "--models", *MODELS, "--runs", RUN]) == 0  # the real CLI
    evaluation = json.loads((ws / "results" / "evaluation" / "evaluation.json").read_text())
    assert scores["split"] == "val" and scores["labels_version"] == version
    for result in evaluation:
        ours = scores["models"][result["name"]]["losses"]
        for mode, loss in result["val_loss_per_mode"].items():
            assert ours[mode]["n"] == result["val_count"][mode] > 0, mode
            assert ours[mode]["loss"] == pytest.approx(loss, abs=1e-6), (result["name"], mode)
            assert ours[mode]["steer"] == pytest.approx(
                result["val_steer_per_mode"][mode], abs=1e-6)
        assert ours["all"]["loss"] == pytest.approx(result["val_loss"], abs=1e-6)
    mn = scores["models"]["multinet-sample"]["losses"]
    mtl = scores["models"]["mtl-sample"]["losses"]
    for mode, delta in scores["delta_loss_percent"].items():
        want = (mtl[mode]["loss"] - mn[mode]["loss"]) / mn[mode]["loss"] * 100
        assert delta == pytest.approx(want, rel=1e-9)
    worst = scores["models"]["mtl-sample"]["worst"]
    assert worst and all(w["model"] == "mtl-sample" for w in worst)
