"""The drawn scale of a moment's paths (multinet.trajectory.drawn_scale): a creeping car's
10 steps are a stub on the image and get stretched to read; a cruising one's are not; a car at
a standstill has no path to stretch."""

from __future__ import annotations

import numpy as np

from multinet.trajectory import (
    CameraParams,
    CarParams,
    drawn_length_px,
    drawn_scale,
    image_strips,
    predict_paths,
    speed_to_motor,
)

CAR, CAMERA = CarParams(), CameraParams()


def path_at(speed_mps: float) -> np.ndarray:
    motor = np.full((1, 10), speed_to_motor(speed_mps, CAR))
    steer = np.full((1, 10), 0.55)
    return predict_paths(steer, motor, car=CAR, dt=1 / 30)


def length(paths: np.ndarray, scale: float) -> float:
    uv, ok = image_strips(paths * scale, CAMERA)
    return float(drawn_length_px(uv, ok, CAMERA).max())


def test_a_creeping_path_is_stretched_until_it_reads() -> None:
    slow = path_at(0.7)
    scale = drawn_scale(slow, CAMERA, 24)
    assert scale > 1 and length(slow, scale) >= 24 > length(slow, 1)


def test_a_cruising_path_is_drawn_as_it_is_and_no_min_means_no_stretch() -> None:
    fast = path_at(4.0)
    assert length(fast, 1) >= 24 and drawn_scale(fast, CAMERA, 24) == 1.0
    assert drawn_scale(path_at(0.7), CAMERA, 0) == 1.0


def test_a_standstill_is_not_stretched() -> None:
    still = np.zeros((1, 11, 2))
    assert drawn_scale(still, CAMERA, 24) == 1.0
