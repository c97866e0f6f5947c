"""viser: a real server on 127.0.0.1, a run with world geometry written by RunWriter, the car
and its paths at a moment; and the batched bicycle against multinet.trajectory's own."""

from __future__ import annotations

import math
import socket
import urllib.request

import numpy as np
import pytest

from multinet.runs import RunWriter
from multinet.trajectory import (
    CameraParams,
    CarParams,
    RunGeometry,
    future_controls,
    predict_path,
    predict_paths,
)
from tests.conftest import known_frame
from viewer.viser_view import (
    PortInUseError,
    ViserScene,
    ViserViewError,
    dead_reckon,
    path_surface,
    to_world,
)


def world_run(path, n: int = 30):
    """A simulated-looking run: a circular path, shrubs, a cone and a box, poses along it."""
    theta = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    centre = np.column_stack([10 * np.cos(theta), 10 * np.sin(theta)])
    pose = np.column_stack([10 * np.cos(theta[:n]), 10 * np.sin(theta[:n]), theta[:n] + np.pi / 2])
    with RunWriter(path, encoding="jpeg", source="sim") as w:
        for i in range(n):
            w.append(known_frame(i, 0), known_frame(i, 1), timestamp=i / 30, steer=0.4,
                     motor=0.65, behavioral=0)
        w.add_dataset("world/centerline", centre.astype(np.float32))
        w.add_dataset("world/half_width", np.full(200, 1.0, np.float32))
        w.add_dataset("world/shrubs", np.array([[12, 0, 0.5], [0, 12, 0.4]], np.float32))
        w.add_dataset("world/shrub_height", np.array([0.8, 0.6], np.float32))
        w.add_dataset("world/obstacles", np.array([[9, 1, 0.3, 0], [1, 9, 0.4, 1]], np.float32))
        w.add_dataset("sim/pose", pose.astype(np.float32))
        w.add_dataset("sim/lead", np.full((n, 2), np.nan, np.float32))
    return path, pose


def nodes(scene: ViserScene) -> set[str]:
    return set(scene.server.scene._handle_from_node_name)


def test_scene_draws_world_car_and_paths(tmp_path):
    path, pose = world_run(tmp_path / "sim.h5")
    with ViserScene() as scene:
        assert scene.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(scene.url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(4096).lower()
        pred = np.concatenate([np.full(10, 0.3), np.full(10, 0.7)])
        scene.show_run(path, predictions={"multinet_s0": np.tile(pred, (30, 1))})
        have = nodes(scene)
        for node in ("/world/path", "/world/edge_left", "/world/shrubs", "/world/obstacles_0",
                     "/world/obstacles_1", "/run/trace", "/moment/car", "/moment/ground_truth",
                     "/moment/predicted/multinet_s0"):
            assert node in have, node
        scene.show_moment(12, {"multinet_s0": pred, "mtl_s0": np.full(20, np.nan)})
        handles = scene.server.scene._handle_from_node_name
        car = handles["/moment/car"]
        np.testing.assert_allclose(car.position[:2], pose[12, :2], atol=1e-5)
        gt = handles["/moment/ground_truth"].points  # (10, 2, 3) segments
        np.testing.assert_allclose(gt[0, 0, :2], pose[12, :2], atol=1e-5)  # starts at the car
        assert "/moment/predicted/mtl_s0" not in nodes(scene)  # a NaN row draws nothing
        assert scene.frame == 12
        with pytest.raises(IndexError, match="frame 30 out of range"):
            scene.show_moment(30)


def test_run_without_world_gets_flat_ground_and_dead_reckoning(make_run):
    path = make_run(n=20, steer=np.full(20, 0.5), motor=np.full(20, 0.75))
    with ViserScene() as scene:
        with pytest.raises(ViserViewError, match="no run is shown"):
            scene.show_moment(0)
        scene.show_run(path)
        assert "/world/ground" in nodes(scene) and "/world/path" not in nodes(scene)
        scene.show_moment(19)
        car = scene.server.scene._handle_from_node_name["/moment/car"]
        assert car.position[0] > 0.5 and abs(car.position[1]) < 1e-6  # drove straight ahead


def test_taken_port_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"viser port {port}"):
            ViserScene(port=port).start()


def test_batched_bicycle_matches_the_trajectory_module():
    rng = np.random.default_rng(0)
    steer, motor = rng.random((40, 10)), rng.random((40, 10))
    car = CarParams(speed_lag_s=0.2)
    batched = predict_paths(steer, motor, car=car, dt=0.05)
    pairs = zip(steer, motor, strict=True)
    single = np.stack([predict_path(s, m, car=car, dt=0.05) for s, m in pairs])
    np.testing.assert_allclose(batched, single, atol=1e-12)


def test_geometry_helpers():
    steer = np.arange(5) / 10
    s, _ = future_controls(steer, steer, stride=2)
    np.testing.assert_allclose(s[0], [0.2, 0.4] + [0.4] * 8)  # t + 2k, held at the end
    pts = to_world(np.array([[1.0, 0.0]]), np.array([2.0, 3.0, math.pi / 2]))
    np.testing.assert_allclose(pts, [[2.0, 4.0]], atol=1e-12)
    v, f = path_surface(np.array([[0.0, 0], [1, 0], [2, 0]]), np.array([0.5, 0.5, 0.5]))
    assert v.shape == (6, 3) and f.shape == (4, 3)
    np.testing.assert_allclose(v[0, :2], [0, 0.5])  # left edge is +y for a path along +x
    poses = dead_reckon(np.full(5, 0.5), np.full(5, 0.75),
                        RunGeometry(CarParams(), CameraParams(), dt=1 / 30))
    assert poses.shape == (5, 3) and np.all(np.diff(poses[:, 0]) > 0)
