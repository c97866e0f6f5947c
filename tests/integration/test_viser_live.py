"""A live drive in viser: the server's real viewers (viser on, Rerun off) on a real workspace,
a real live session driving the simulated world with a constant policy.

The drive draws through the scene builder a recorded run uses (the node names of its own run
replayed, the model's palette colour); a selection made while it drives waits instead of
removing the live car (issue 19.10: "Cannot assign to 'position' on a removed BoxHandle" 30
times a second), and is shown once the drive ends.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from multinet.runs import Run
from multinet.sim import ConstantPolicy
from tests.integration.conftest import write_run
from tests.integration.test_viser_view import world_run
from viewer.live import LiveModels
from viewer.live_drive import LiveConfig, LiveSession
from viewer.live_views import LiveViews
from viewer.palette import model_colors, rgb
from viewer.settings import Settings
from viewer.store import RunStore
from viewer.viewers import Selection, ViewServices
from viewer.workspace import Workspace


@pytest.fixture
def views(tmp_path: Path) -> Iterator[ViewServices]:
    ws = Workspace.open(tmp_path / "ws")
    world_run(ws.runs / "recorded.h5")
    write_run(ws.runs / "plain.h5", n=30)
    store = RunStore(ws)
    services = ViewServices(Settings(workspace=ws.root, port=0, rerun=False), store,
                            LiveModels(ws, store))
    services.start()
    deadline = time.monotonic() + 30
    while services.viser.service is None:
        assert services.viser.reason == "starting", services.viser.reason
        assert time.monotonic() < deadline
        time.sleep(0.05)
    yield services
    services.stop()
    store.close()


def handles(views: ViewServices) -> dict:
    return dict(views.viser.service.server.scene._handle_from_node_name)  # noqa: SLF001


def wait(what, seconds: float = 20) -> None:  # noqa: ANN001
    deadline = time.monotonic() + seconds
    while not what():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def test_a_selection_while_driving_waits_and_the_live_car_keeps_moving(
        views: ViewServices, tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING)
    session = LiveSession(LiveConfig(model="const", start_s=5.0, max_seconds=4.0),
                          ConstantPolicy(0.45, 0.7), tmp_path / "live.h5", name="live")
    live = LiveViews(session, services=views)
    session.start()
    live.start()
    try:
        wait(lambda: live.viser is not None and "/moment/car" in handles(views))
        scene = views.viser.service
        assert scene.held
        # the live drive draws the recorded run's nodes, in the model's palette colour
        have = handles(views)
        for node in ("/world/path", "/world/edge_left", "/world/shrubs", "/moment/car"):
            assert node in have, node
        wait(lambda: "/moment/predicted/const" in handles(views))
        colour = handles(views)["/moment/predicted/const"].colors
        assert tuple(np.asarray(colour).reshape(-1, 3)[0]) == rgb(model_colors(["const"])
                                                                  ["const"])
        wait(lambda: "/run/trace" in handles(views))
        # the page selects a recorded run while the drive runs: the selection waits
        views.select(Selection("recorded", 12))
        time.sleep(0.5)
        car = handles(views)["/moment/car"]
        before = np.array(car.position)
        time.sleep(0.6)
        car = handles(views)["/moment/car"]  # the live car: still there, still moving
        assert not car._impl.removed  # noqa: SLF001
        assert np.linalg.norm(np.array(car.position) - before) > 0.05
        assert "/moment/ground_truth" not in handles(views)  # live: no recorded future
        live_nodes = set(handles(views))
        assert scene.frame is None  # the recorded run is not shown yet
        assert "live drive" in views.public()["viser"]["reason"]
        assert session.wait(30) and session.run_path is not None
    finally:
        session.stop()
        live.stop()
    # the drive let go: the selection is shown, the car where the recorded run has it
    wait(lambda: scene.frame == 12 and not scene.held)
    assert views.public()["viser"]["reason"] is None
    car = handles(views)["/moment/car"]
    theta = np.linspace(0, 2 * np.pi, 200, endpoint=False)[12]  # world_run's pose at 12
    np.testing.assert_allclose(car.position[:2], [10 * np.cos(theta), 10 * np.sin(theta)],
                               atol=1e-4)
    assert "/moment/ground_truth" in handles(views)
    # the drive's own run, replayed with its model's predictions: the nodes the drive drew
    with Run(session.run_path) as run:
        n = len(run)
    scene.show_run(session.run_path, predictions={"const": np.tile([0.45] * 10 + [0.7] * 10,
                                                                   (n, 1))})
    replay_nodes = set(handles(views))
    assert live_nodes == replay_nodes - {"/moment/ground_truth"}, live_nodes ^ replay_nodes
    problems = [r.getMessage() for r in caplog.records if "removed" in r.getMessage()
                or r.levelno >= logging.ERROR]
    assert problems == [], problems[:3]
