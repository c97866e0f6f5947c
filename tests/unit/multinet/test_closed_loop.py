"""Closed loop: autonomy of constructed drives by hand, statistics over routes, real drives by
a saved network in the simulated world, written as replayable runs."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from multinet.checkpoints import list_models, save_checkpoint
from multinet.closed_loop import (
    DriveConfig,
    Driver,
    DriveResult,
    autonomy_of_run,
    data_runs,
    delta_loss,
    drive_models,
    make_routes,
    model_policy,
    realtime_factor,
    summarize,
)
from multinet.modes import OperationMode
from multinet.nets import NetConfig, build_net
from multinet.runs import Run
from multinet.validate import validate

MODES = ["direct", "follow", "furtive"]


def constant_net(steer: float, motor: float, kind: str = "multinet") -> torch.nn.Module:
    """A real Z2Color whose output is the same whatever it sees: fc2 weights zero, bias set."""
    net = build_net(NetConfig(kind=kind)).eval()
    with torch.no_grad():
        net.head.fc2.weight.zero_()
        net.head.fc2.bias[:10], net.head.fc2.bias[10:] = steer, motor
    return net


def save_constant(folder: Path, name: str, steer: float, motor: float) -> Path:
    path = folder / f"{name}.safetensors"
    save_checkpoint(path, constant_net(steer, motor), {"kind": "multinet", "modes": MODES,
                                                       "epoch": 1, "name": name})
    return path


def test_autonomy_of_a_constructed_drive_equals_the_hand_count(
        make_run: Callable[..., Path]) -> None:
    # 10 expert frames (not a trial), 30 autonomous, 15 correctional, 45 autonomous, at 30 Hz:
    # elapsed 90 frames = 3.0 s, corrected 15 frames = 0.5 s -> (1 - 0.5 / 3.0) x 100
    op = np.array([0] * 10 + [1] * 30 + [2] * 15 + [1] * 45)
    stats_ = autonomy_of_run(make_run(n=100, operation=op))
    assert stats_["autonomy"] == pytest.approx(100 * (1 - 0.5 / 3.0))
    assert stats_["elapsed_s"] == pytest.approx(3.0)
    assert stats_["corrected_s"] == pytest.approx(0.5)
    assert stats_["corrections"] == 1


def test_two_corrections_and_a_purely_expert_run(make_run: Callable[..., Path]) -> None:
    op = np.array([1] * 20 + [2] * 6 + [1] * 4 + [2] * 30)  # 60 frames, 36 corrected
    got = autonomy_of_run(make_run(n=60, operation=op, name="a.h5"))
    assert got["autonomy"] == pytest.approx(40.0) and got["corrections"] == 2
    assert autonomy_of_run(make_run(n=30, name="b.h5"))["autonomy"] is None


def _result(model: str, mode: str, autonomy: float, elapsed: float = 10.0) -> DriveResult:
    return DriveResult(model, "multinet", mode, "r00", "x.h5", autonomy, elapsed,
                       elapsed * (1 - autonomy / 100), 1, 50.0, True, elapsed, elapsed / 20)


def test_summary_mean_and_95_ci_over_routes() -> None:
    rows = summarize([_result("m", "direct", a) for a in (80.0, 90.0, 100.0)]
                     + [_result("m", "follow", 70.0)])
    direct, follow = rows
    half = stats.t.ppf(0.975, 2) * 10.0 / math.sqrt(3)  # s = 10 over three routes
    assert (direct["mean"], direct["n"]) == (pytest.approx(90.0), 3)
    assert (direct["low"], direct["high"]) == (pytest.approx(90 - half), pytest.approx(90 + half))
    assert direct["pooled"] == pytest.approx(90.0)
    assert follow["n"] == 1 and math.isnan(follow["low"])  # one route: no interval
    assert realtime_factor([_result("m", "direct", 90.0)]) == pytest.approx(20.0)


def test_delta_loss_between_mtl_and_multinet() -> None:
    val = [{"kind": "multinet", "val_loss": 0.01, "val_loss_per_mode": {"direct": 0.01}},
           {"kind": "mtl", "val_loss": 0.015, "val_loss_per_mode": {"direct": 0.012}}]
    assert delta_loss(val) == {"direct": pytest.approx(20.0), "overall": pytest.approx(50.0)}
    assert delta_loss(val[:1]) == {}


def test_routes_are_the_same_for_every_model() -> None:
    config = DriveConfig(routes=4, seed=3)
    a, b = make_routes(config, 200.0), make_routes(config, 200.0)
    assert a == b and [r.start_s for r in a] == [0.0, 50.0, 100.0, 150.0]
    assert len({r.seed for r in a}) == 4
    with pytest.raises(ValueError, match="unknown behavioral mode"):
        DriveConfig(modes=("direct", "sideways"))


def test_a_network_drives_routes_and_the_safety_driver_corrects_it(tmp_path: Path) -> None:
    """Hard left at speed leaves the path: corrections; the runs replay and validate."""
    save_constant(tmp_path / "models", "left", steer=0.0, motor=0.75)
    save_constant(tmp_path / "models", "straight", steer=0.5, motor=0.6)
    drivers = [Driver(i.name, i.kind, i.modes, model_policy(i))
               for i in list_models(tmp_path / "models")]
    config = DriveConfig(modes=("direct",), routes=2, distance_m=None, seconds=4.0)
    events: list[dict] = []
    results = drive_models(drivers, config, tmp_path / "runs" / "drives" / "t", events.append)
    assert [e["done"] for e in events] == [0, 1, 2, 3, 4] and events[0]["result"] is None
    left = [r for r in results if r.model == "left"]
    assert all(r.corrections >= 1 and r.autonomy < 100 for r in left)
    for r in results:
        assert validate(Path(r.path)) == []
        with Run(r.path) as run:
            op = run.operation
            assert len(run) == 120 and run.attrs["policy"] == r.model
        corrected = np.count_nonzero(op == OperationMode.CORRECTIONAL) / 30.0
        assert r.corrected_s == pytest.approx(corrected)
        assert r.autonomy == pytest.approx((1 - corrected / 4.0) * 100)
    # the same routes: both models start where the other did
    assert [r.route for r in left] == ["r00", "r01"]
    rows = summarize(results)
    assert {row["model"] for row in rows} == {"left", "straight"}
    assert data_runs(tmp_path) == []  # drives are not recorded data


def test_distance_ends_a_drive(tmp_path: Path) -> None:
    save_constant(tmp_path / "models", "slow", steer=0.5, motor=0.62)
    info = list_models(tmp_path / "models")[0]
    config = DriveConfig(modes=("direct",), routes=1, distance_m=1.5, seconds=10.0)
    (r,) = drive_models([Driver(info.name, info.kind, info.modes, model_policy(info))], config,
                        tmp_path / "out")
    assert r.finished and r.sim_s < 10.0 and r.distance_m == pytest.approx(1.5, abs=0.2)


@pytest.mark.slow
def test_evaluate_drive_as_a_server_job(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """`evaluate --drive` in the job worker's child process: progress events, JSON, CSV, runs."""
    import json
    import subprocess
    import sys

    ws = tmp_path / "ws"
    save_constant(ws / "models", "left", steer=0.0, motor=0.75)
    events = tmp_path / "events.jsonl"
    cmd = [sys.executable, "-m", "viewer.job_worker", "--events", str(events), "--",
           "evaluate", str(ws), "--drive", "--models", "left", "--modes", "direct,follow",
           "--routes", "1", "--distance", "0", "--seconds", "2", "--name", "e1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ws)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "autonomy %" in done.stdout and "left" in done.stdout
    lines = [json.loads(line) for line in events.read_text().splitlines()]
    progress = [e["progress"] for e in lines if "progress" in e]
    assert progress[-1] == 1.0 and any(0 < p < 1 for p in progress)
    assert any(e.get("result", {}).get("results") == "results/e1/autonomy.json" for e in lines)
    doc = json.loads((ws / "results" / "e1" / "autonomy.json").read_text())
    assert [(r["model"], r["mode"], r["n"]) for r in doc["summary"]] == [
        ("left", "direct", 1), ("left", "follow", 1)]
    for drive in doc["drives"]:
        assert validate(ws / drive["path"]) == []
        assert drive["path"].startswith("runs/drives/e1/")
    csv_rows = (ws / "results" / "e1" / "autonomy.csv").read_text().splitlines()
    assert csv_rows[0].startswith("model,kind,mode,routes,autonomy_mean") and len(csv_rows) == 3
    from viewer.routers.results import read_results
    from viewer.workspace import Workspace

    listed = {r.name: [f.name for f in r.files] for r in read_results(Workspace.open(ws))}
    assert listed["e1"] == ["autonomy.csv", "autonomy.json"]  # what GET /api/v1/results lists
    from viewer.cli import main

    assert main(cmd[cmd.index("evaluate"):]) == 2  # the same name again: refused, one line
    assert "--force" in capsys.readouterr().err
