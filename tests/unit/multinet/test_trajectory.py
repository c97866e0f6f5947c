"""The one kinematic model: steer/motor -> path on the ground -> pixels, and the parameters."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from multinet.runs import Run, RunWriter
from multinet.trajectory import (
    CameraParams,
    CarParams,
    ParamsError,
    motor_to_speed,
    pixel_rays,
    predict_path,
    project_to_image,
    speed_to_motor,
    steer_to_wheel_angle,
)


def test_steer_and_motor_mappings_follow_the_paper() -> None:
    assert steer_to_wheel_angle(0.5) == 0.0
    assert steer_to_wheel_angle(0.0) == pytest.approx(math.radians(25))  # full left: +y
    assert steer_to_wheel_angle(1.0) == pytest.approx(-math.radians(25))
    assert motor_to_speed(0.5) == 0.0 and motor_to_speed(1.0) == 9.0 and motor_to_speed(0.0) == -9.0
    assert speed_to_motor(motor_to_speed(0.63)) == pytest.approx(0.63)


def test_straight_path_has_the_expected_length() -> None:
    path = predict_path(np.full(10, 0.5), np.full(10, 0.6))
    assert path.shape == (11, 2) and (path[0] == 0).all()
    speed = motor_to_speed(0.6)
    assert path[-1, 0] == pytest.approx(10 * speed / 30)
    assert np.abs(path[:, 1]).max() == pytest.approx(0.0)


def test_right_steer_turns_right_and_left_turns_left_symmetrically() -> None:
    right = predict_path(np.full(10, 0.8), np.full(10, 0.65))
    left = predict_path(np.full(10, 0.2), np.full(10, 0.65))
    assert right[-1, 1] < -0.01 < 0.01 < left[-1, 1]
    np.testing.assert_allclose(right[:, 1], -left[:, 1], atol=1e-12)


def test_speed_lag_shortens_the_path_from_standstill() -> None:
    steady = predict_path(np.full(10, 0.5), np.full(10, 0.7))
    from_rest = predict_path(np.full(10, 0.5), np.full(10, 0.7), speed0=0.0)
    assert 0 < from_rest[-1, 0] < 0.6 * steady[-1, 0]


def test_params_round_trip_through_a_run_file(tmp_path: Path) -> None:
    car, cam = CarParams(wheelbase_m=0.28), CameraParams(hfov_deg=80.0, width=84, height=47)
    path = tmp_path / "r.h5"
    with RunWriter(
        path,
        height=47,
        width=84,
        encoding="raw",
        attrs={"car": car.to_attrs(), "camera": cam.to_attrs()},
    ) as w:
        w.append(
            np.zeros((47, 84, 3), np.uint8),
            np.zeros((47, 84, 3), np.uint8),
            timestamp=0.0,
            steer=0.5,
            motor=0.5,
            behavioral=0,
        )
    with Run(path) as r:
        assert CarParams.from_attrs(r.attrs["car"]) == car
        assert CameraParams.from_attrs(r.attrs["camera"]) == cam


def test_bad_params_are_refused_with_the_field_named() -> None:
    with pytest.raises(ParamsError, match="wheelbase_m"):
        CarParams(wheelbase_m=0)
    with pytest.raises(ParamsError, match="unknown field"):
        CameraParams.from_attrs({"fov": 90})


def test_far_point_ahead_projects_to_the_centre_column_at_the_horizon() -> None:
    cam = CameraParams()
    uv, ok = project_to_image(np.array([[1000.0, cam.baseline_m / 2, cam.height_m]]), cam, "left")
    horizon = cam.height / 2 - cam.focal_px * math.tan(math.radians(cam.pitch_deg))
    assert ok[0] and uv[0, 0] == pytest.approx(cam.width / 2) and uv[0, 1] == pytest.approx(horizon)
    uv, ok = project_to_image(np.array([[-1.0, 0.0]]), cam)
    assert not ok[0] and np.isnan(uv[0]).all()


def test_projection_inverts_the_pixel_rays() -> None:
    cam = CameraParams()
    rays = pixel_rays(cam, "right")
    i, j = 80, 30  # a pixel that sees the ground
    d = rays[i, j]
    origin = cam.position("right")
    ground = origin + d * (origin[2] / -d[2])
    uv, ok = project_to_image(ground[None, :2], cam, "right")
    assert ok[0]
    np.testing.assert_allclose(uv[0], [j + 0.5, i + 0.5], atol=1e-6)


def test_stereo_pair_sees_a_near_point_with_disparity() -> None:
    cam = CameraParams()
    p = np.array([[2.0, 0.0]])
    ul, _ = project_to_image(p, cam, "left")
    ur, _ = project_to_image(p, cam, "right")
    # a point on the centre line is right of the left camera's centre and left of the right's
    assert ul[0, 0] > cam.width / 2 > ur[0, 0]


def test_batched_bicycle_equals_the_scalar_one_the_simulator_steps_with() -> None:
    from multinet.trajectory import predict_paths

    rng = np.random.default_rng(3)
    steer, motor = rng.random((16, 10)), rng.random((16, 10))
    car = CarParams(speed_lag_s=0.25)
    for dt in (1 / 30, 3 / 30):  # stride 1 and 3
        batched = predict_paths(steer, motor, car=car, dt=dt)  # (16, 11, 2)
        pairs = zip(steer, motor, strict=True)
        single = np.stack([predict_path(s, m, car=car, dt=dt) for s, m in pairs])
        np.testing.assert_allclose(batched, single, atol=1e-12)


def test_world_transform_dead_reckoning_and_future_controls() -> None:
    from multinet.trajectory import (
        CameraParams,
        RunGeometry,
        dead_reckon,
        future_controls,
        predicted_path,
        to_world,
    )

    pts = to_world(np.array([[1.0, 0.0], [0.0, 1.0]]), (2.0, 3.0, math.pi / 2))
    np.testing.assert_allclose(pts, [[2.0, 4.0], [1.0, 3.0]], atol=1e-12)
    s, m = future_controls(np.arange(30) / 30, np.full(30, 0.6), stride=2)
    assert s.shape == (30, 10) and s[0, 0] == pytest.approx(2 / 30) and s[0, 9] == 20 / 30
    assert s[25].tolist() == [27 / 30, 29 / 30] + [29 / 30] * 8  # held at the end
    geometry = RunGeometry(CarParams(), CameraParams(), dt=3 / 30, stride=3)
    poses = dead_reckon(np.full(40, 0.5), np.full(40, 0.75), geometry)  # straight ahead
    assert poses.shape == (40, 3) and np.all(np.diff(poses[:, 0]) > 0)
    np.testing.assert_allclose(poses[:, 1:], 0.0, atol=1e-12)
    prediction = np.concatenate([np.full(10, 0.5), np.full(10, 0.75)])
    path = predicted_path(prediction, 4.5, CarParams())
    assert path.shape == (11, 2) and path[1, 0] == pytest.approx(4.5 / 30, rel=1e-6)
