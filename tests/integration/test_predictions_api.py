"""The one prediction path through a real server: the mode map, aligned predictions with their
errors and split, failures reported once, and hostile checkpoints beside good ones.

One server (no Rerun, no viser) over a workspace with a model trained here on follow and
furtive only, an MTL group with a member missing, and five hostile checkpoints.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import safetensors.torch
import torch

from multinet.checkpoints import list_models, load_predictor
from multinet.moment_images import MomentImages
from multinet.moments import MomentConfig
from multinet.runs import Run
from multinet.train import TrainConfig, train
from tests.integration.conftest import Server, start_server, stop_server, write_model, write_run

TWO_MODES = "two-mode"  # trained with --modes follow,furtive: follow is ITS index 0
N = 90
HOSTILE = {  # file stem -> the multinet metadata string of a hostile checkpoint
    "deep": "[" * 100_000 + "]" * 100_000,
    "a-list": json.dumps([1, 2, 3]),
    "modes-five": json.dumps({"kind": "multinet", "modes": 5, "config": {"kind": "multinet"}}),
    "mtl-no-mode": json.dumps({"kind": "mtl", "group": "mtl-no-mode", "modes": ["direct"],
                               "config": {"kind": "mtl"}}),
    "no-config": json.dumps({"kind": "multinet", "modes": ["direct", "follow"]}),
}


def _follow_furtive_run(path: Path) -> Path:
    """A run of follow and furtive frames only (direct would be refused by the two-mode model)."""
    write_run(path, n=N)
    import h5py

    with h5py.File(path, "r+") as f:  # the writer's thirds -> follow / furtive every 5 frames
        f["mode/behavioral"][...] = 1 + (np.arange(N) // 5) % 2
    return path


def _hostile(folder: Path) -> None:
    from multinet.nets import NetConfig

    for stem, text in HOSTILE.items():
        data = safetensors.torch.save({"w": torch.zeros(2)}, metadata={"multinet": text})
        (folder / f"{stem}.safetensors").write_bytes(data)
    misfit = json.dumps({"kind": "multinet", "modes": ["direct", "follow", "furtive"],
                         "config": NetConfig().to_dict()})  # good metadata, weights of nothing
    data = safetensors.torch.save({"w": torch.zeros(2)}, metadata={"multinet": misfit})
    (folder / "misfit.safetensors").write_bytes(data)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("predictions")
    for sub in ("runs", "models", "results"):
        (root / sub).mkdir()
    run = _follow_furtive_run(root / "runs" / "ff.h5")
    write_run(root / "runs" / "thirds.h5", n=N)  # direct, follow, furtive
    train(TrainConfig(
        runs=(str(run),), models_dir=str(root / "models"), name=TWO_MODES,
        mode_names=("follow", "furtive"), epochs=1, batch_size=6, moments_per_epoch=12,
        moments=MomentConfig(segment_frames=30, val_fraction=0.5), threads=1, seed=1,
        val_batch_size=64, keep_state=False,
    ))
    write_model(root / "models", "mtl_broken", kind="mtl")
    (root / "models" / "mtl_broken-furtive.safetensors").unlink()  # listed, cannot predict furtive
    write_model(root / "models", "good")
    _hostile(root / "models")
    return root


@pytest.fixture(scope="module")
def api(workspace: Path) -> Iterator[httpx.Client]:
    server: Server = start_server(workspace, "--no-rerun", "--no-viser")
    try:
        with httpx.Client(base_url=f"{server.url}/api/v1", timeout=30) as c:
            yield c
    finally:
        stop_server(server.proc)


def _ready(api: httpx.Client, url: str, params: dict, timeout: float = 120) -> httpx.Response:
    deadline = time.monotonic() + timeout
    while True:
        r = api.get(url, params=params)
        if r.status_code != 202:
            return r
        assert time.monotonic() < deadline, f"{url} still computing: {r.text}"
        time.sleep(0.1)


def test_a_follow_frame_reaches_the_model_as_its_own_follow_index(
    api: httpx.Client, workspace: Path
) -> None:
    (info,) = [m for m in list_models(workspace / "models") if m.name == TWO_MODES]
    assert info.modes == ["follow", "furtive"]
    predictor = load_predictor(info)
    frame = 12  # frames 10..14 are follow (BehavioralMode 1): the model's index 0
    with Run(workspace / "runs" / "ff.h5") as run:
        assert run.behavioral_names[int(run.behavioral[frame])] == "follow"
        x = torch.empty((1, 12, 94, 168))
        MomentImages(run).write(frame, x[0])
    own = predictor(x, torch.tensor([0]))[0].numpy()  # (20,) follow, as the model knows it
    wrong = predictor(x, torch.tensor([1]))[0].numpy()  # what passing the run's index gives
    assert np.abs(own - wrong).max() > 1e-5, "the test could not tell the two modes apart"

    one = api.get(f"/runs/ff/predictions/{frame}", params={"model": TWO_MODES}).json()
    assert one["mode"] == "follow" and one["frames"] == list(range(frame + 1, frame + 11))
    np.testing.assert_allclose(one["steer"] + one["motor"], own, atol=1e-5)

    whole = _ready(api, "/runs/ff/predictions", {"model": TWO_MODES})
    assert whole.status_code == 200, whole.text
    body = whole.json()
    np.testing.assert_allclose(body["values"][frame], own, atol=1e-5)
    assert body["stride"] == 1 and body["offsets"] == list(range(1, 11))
    assert len(body["error"]) == len(body["split"]) == N
    gt = np.asarray(Run(workspace / "runs" / "ff.h5").steer)
    motor = np.asarray(Run(workspace / "runs" / "ff.h5").motor)
    want = ((own[9] - gt[frame + 10]) ** 2 + (own[19] - motor[frame + 10]) ** 2) / 2
    assert body["error"][frame] == pytest.approx(want, abs=1e-6)
    assert body["error"][0] is None and body["error"][N - 10] is None
    assert set(body["split"]) <= {"train", "val", None} and "val" in body["split"]


def test_a_mode_the_model_lacks_is_a_clear_422_at_once(api: httpx.Client) -> None:
    r = api.get("/runs/thirds/predictions", params={"model": TWO_MODES})
    assert r.status_code == 422
    assert "not trained on mode 'direct'" in r.json()["detail"]
    r = api.get("/runs/thirds/predictions/0", params={"model": TWO_MODES})
    assert r.status_code == 422 and "direct" in r.json()["detail"]


def test_a_failed_prediction_is_reported_once_and_not_recomputed(api: httpx.Client) -> None:
    first = _ready(api, "/runs/thirds/predictions", {"model": "mtl_broken"})
    assert first.status_code == 422, first.text
    reason = first.json()["detail"]
    assert "furtive" in reason, reason
    again = [api.get("/runs/thirds/predictions", params={"model": "mtl_broken"})
             for _ in range(5)]
    # each poll answers the kept failure at once (`_ready` above is the only wait)
    assert all(r.status_code == 422 and r.json()["detail"] == reason for r in again)
    scores = api.get("/runs/thirds/scores", params={"models": "good,mtl_broken"})
    assert scores.status_code == 422 and "mtl_broken" in scores.json()["detail"]
    # a checkpoint whose weights do not fit its network: the load is not retried every poll
    answers = [api.get("/runs/thirds/predictions", params={"model": "misfit"}) for _ in range(3)]
    assert all(r.status_code == 422 for r in answers)
    assert len({r.json()["detail"] for r in answers}) == 1
    assert "does not fit" in answers[0].json()["detail"]


def test_hostile_checkpoints_are_listed_with_their_error_and_the_rest_work(
    api: httpx.Client,
) -> None:
    models = {m["name"]: m for m in api.get("/models").json()}
    for stem in HOSTILE:
        assert models[stem]["error"], stem
        assert models[stem]["kind"] == "unknown"
        r = api.get("/runs/thirds/predictions", params={"model": stem})
        assert r.status_code == 422 and "cannot be used" in r.json()["detail"]
    assert "nested" in models["deep"]["error"] and "JSON object" in models["a-list"]["error"]
    assert "'modes'" in models["modes-five"]["error"]
    assert "'mode'" in models["mtl-no-mode"]["error"]
    assert "config" in models["no-config"]["error"]
    assert models["good"]["error"] is None and models["good"]["color"].startswith("#")
    assert api.get("/models/deep").json()["error"]
    ok = _ready(api, "/runs/thirds/predictions", {"model": "good"})
    assert ok.status_code == 200 and len(ok.json()["values"]) == N
    drive = api.post("/drive", json={"model": "good", "max_seconds": 5})
    assert drive.status_code == 201, drive.text
    assert api.post("/drive/stop", json={"token": drive.json()["token"]}).status_code == 200
    bad = api.post("/drive", json={"model": "deep", "max_seconds": 5})
    assert bad.status_code == 422 and "cannot be used" in bad.json()["detail"]


def test_palette_and_model_colours(api: httpx.Client) -> None:
    from viewer.palette import model_colors, public

    assert api.get("/palette").json() == public()
    models = api.get("/models").json()
    assert {m["name"]: m["color"] for m in models} == model_colors(m["name"] for m in models)


def test_scores_of_a_run_with_two_models(api: httpx.Client) -> None:
    r = _ready(api, "/runs/ff/scores", {"models": f"{TWO_MODES},good", "split": "all"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["split"] == "all" and body["modes"] == ["direct", "follow", "furtive"]
    two = body["models"][TWO_MODES]
    assert two["losses"]["direct"] == {"loss": None, "steer": None, "motor": None, "n": 0}
    n = two["losses"]["follow"]["n"] + two["losses"]["furtive"]["n"]
    assert two["losses"]["all"]["n"] == n > 0
    assert all(w["model"] == TWO_MODES for w in two["worst"])
    assert body["delta_loss_percent"] is None  # no MTL model among the two
    assert body["disagreement"]["models"] == [TWO_MODES, "good"]
    assert api.get("/runs/ff/scores", params={"models": "good", "split": "x"}).status_code == 422
    assert api.get("/runs/ff/scores", params={"models": ""}).status_code == 422
    assert api.get("/runs/ff/scores", params={"models": "nope"}).status_code == 404


def test_trajectories_follow_the_alignment_rule(api: httpx.Client, workspace: Path) -> None:
    frame = 12
    body = api.get(f"/runs/ff/trajectories/{frame}", params={"models": TWO_MODES}).json()
    with Run(workspace / "runs" / "ff.h5") as run:
        want = np.asarray(run.steer)[frame + 1 : frame + 11]  # frames t+1 .. t+10
    np.testing.assert_allclose(body["ground_truth"]["steer"], want, atol=1e-6)
    one = api.get(f"/runs/ff/predictions/{frame}", params={"model": TWO_MODES}).json()
    np.testing.assert_allclose(body["models"][TWO_MODES]["steer"], one["steer"], atol=1e-6)
    assert len(body["models"][TWO_MODES]["path"]) == 11
