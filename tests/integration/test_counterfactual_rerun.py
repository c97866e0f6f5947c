"""Counterfactual paths in a Rerun recording, read back: every mode's entity in both cameras,
each frame's recorded mode drawn wide, the points those of the one trajectory model."""

from __future__ import annotations

import numpy as np
import torch

from multinet.checkpoints import Predictor
from multinet.counterfactual import mode_paths, predict_run_modes
from multinet.nets import NetConfig, build_net
from multinet.runs import Run
from multinet.trajectory import image_strips, run_geometry
from tests.integration.test_rerun_view import read_back, verify
from tests.mode_blind import MODES
from viewer.palette import BEHAVIORAL, rgba32
from viewer.rerun_recording import COUNTERFACTUAL_RADIUS, RECORDED_RADIUS
from viewer.rerun_view import export_rrd


def test_a_recording_holds_every_modes_path_with_the_recorded_one_wide(make_run, tmp_path):
    behavioral = np.array([0] * 4 + [1] * 4 + [2] * 4)
    path = make_run(n=12, behavioral=behavioral, encoding="jpeg", name="cf.h5")
    torch.manual_seed(2)
    predictor = Predictor("mn", "multinet", {0: build_net(NetConfig())}, MODES)
    values = predict_run_modes(predictor, path, 12, 3, batch=6)
    out = export_rrd(path, tmp_path / "cf.rrd", stride=1,
                     counterfactuals={"mn": (values, MODES)})
    assert verify(out).returncode == 0
    rows = read_back(out)
    with Run(path) as run:
        geo = run_geometry(run, 1)
    paths = mode_paths(values, geo)  # (12, 3, 11, 2)
    for side in ("left", "right"):
        for k, mode in enumerate(MODES):
            entity = rows[f"/camera/{side}/counterfactual/mn/{mode}"]
            assert entity["frame"] == list(range(12))
            radii = [r[0] for r in entity["LineStrips2D:radii"]]
            wide = behavioral == k
            np.testing.assert_allclose(np.array(radii)[wide], float(RECORDED_RADIUS))
            np.testing.assert_allclose(np.array(radii)[~wide], float(COUNTERFACTUAL_RADIUS))
            colors = entity["static:LineStrips2D:colors"][0]
            assert colors == [rgba32(BEHAVIORAL[mode])]
            uv, ok = image_strips(paths[:, k], geo.camera, side)
            strip = np.array(entity["LineStrips2D:strips"][5][0])  # frame 5's visible points
            np.testing.assert_allclose(strip, uv[5][ok[5]], atol=1e-3)


def test_the_page_toggle_puts_every_mode_in_the_shown_recording(tmp_path):
    """POST /views/select with counterfactual: the shown run's recording gains the first
    model's counterfactual entities once they are computed."""
    import time
    from urllib.parse import parse_qs, urlparse

    from tests.integration.conftest import start_server, stop_server, write_model, write_run
    from tests.integration.test_rerun_view import read_back

    root = tmp_path / "ws"
    for sub in ("runs", "models"):
        (root / sub).mkdir(parents=True)
    write_run(root / "runs" / "short.h5", n=24)
    write_model(root / "models", "mn")
    server = start_server(root, "--no-viser")
    try:
        with server.client() as c:
            body = {"run": "short", "frame": 5, "models": ["mn"], "counterfactual": True}
            r = c.post("/api/v1/views/select", json=body)
            assert r.status_code == 200 and r.json()["selection"] == body
            deadline = time.monotonic() + 180
            while True:
                url = c.get("/api/v1/views").json()["rerun"]["url"] or ""
                recording = parse_qs(urlparse(url).query).get("url", [None])[0]
                if recording:
                    rrd = tmp_path / "shown.rrd"
                    rrd.write_bytes(c.get(recording).content)
                    rows = read_back(rrd)
                    if "/camera/left/counterfactual/mn/furtive" in rows:
                        break
                assert time.monotonic() < deadline, "the counterfactuals never reached Rerun"
                time.sleep(0.5)
            for mode in MODES:
                assert rows[f"/camera/right/counterfactual/mn/{mode}"]["frame"] == list(range(24))
    finally:
        stop_server(server.proc)
