"""Where a moment's 10 steer and 10 motor values take the car: paths for Rerun and viser.

Both views draw the same things: the ground-truth future path (from the recorded steer and
motor after the moment) and each model's predicted path, on the ground (viser) and projected
into the camera images (Rerun). `multinet.trajectory` holds the one kinematic model; this module
only applies it to many moments at once, since an export draws a path for every frame of a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from multinet.moments import N_STEPS, target_frames
from multinet.runs import Run
from multinet.trajectory import (
    CameraParams,
    CarParams,
    ParamsError,
    Side,
    motor_to_speed,
    project_to_image,
    steer_to_wheel_angle,
)

STRIDE = 1  # frames between a moment's values: the paper's 33 ms at 30 Hz
# Colours of the series, the same in Rerun and viser: readable on camera frames and on light and
# dark backgrounds alike. Models take MODEL_COLORS in the order they are given.
GT_COLOR = (20, 200, 120)
MODEL_COLORS = ((255, 140, 0), (40, 120, 255), (230, 50, 200), (240, 210, 0), (230, 40, 40))


def series_color(index: int) -> tuple[int, int, int]:
    """The colour of the `index`-th model."""
    return MODEL_COLORS[index % len(MODEL_COLORS)]


@dataclass(frozen=True)
class RunGeometry:
    """The car and camera a run was recorded with, and the time between a moment's values."""

    car: CarParams
    camera: CameraParams
    dt: float  # seconds between successive steer/motor values of a moment


def run_geometry(run: Run, stride: int = STRIDE) -> RunGeometry:
    """Car and camera from the run attributes `car` / `camera`; defaults where a run has none.

    A run without camera parameters (recorded elsewhere, or a test run) gets the default
    camera resized to the run's frames, so projected paths still land on its images.
    """
    attrs = run.attrs
    try:
        car = CarParams.from_attrs(attrs["car"]) if isinstance(attrs.get("car"), dict) else None
        if isinstance(attrs.get("camera"), dict):
            camera = CameraParams.from_attrs(attrs["camera"])
        else:
            camera = CameraParams(width=run.width, height=run.height)
    except (ParamsError, TypeError, ValueError) as e:
        raise ParamsError(f"{run.path.name}: bad car/camera attributes ({e})") from None
    return RunGeometry(car or CarParams(), camera, stride / run.frame_rate)


def predict_paths(
    steer: np.ndarray, motor: np.ndarray, *, car: CarParams, dt: float
) -> np.ndarray:
    """`multinet.trajectory.predict_path` for B moments at once: (B, 10) x 2 -> (B, 11, 2).

    The same kinematic bicycle, step for step (tests check it against `predict_path`), written
    over arrays because a 10,000-frame export needs tens of thousands of paths and the scalar
    version costs about 250 us each. speed0 is the first motor value's target speed, as there.
    """
    steer = np.asarray(steer, dtype=np.float64)
    motor = np.asarray(motor, dtype=np.float64)
    if steer.shape != motor.shape or steer.ndim != 2:
        raise ValueError(f"steer and motor must be (B, K) alike, got {steer.shape}, {motor.shape}")
    b, k = steer.shape
    x, y, yaw = np.zeros(b), np.zeros(b), np.zeros(b)
    v = motor_to_speed(motor[:, 0], car)  # (B,) m/s
    alpha = 1.0 if car.speed_lag_s == 0 else 1.0 - math.exp(-dt / car.speed_lag_s)
    out = np.zeros((b, k + 1, 2))
    for i in range(k):
        target = motor_to_speed(motor[:, i], car)  # (B,)
        v_new = v + (target - v) * alpha
        v_mean = 0.5 * (v + v_new)
        yaw_rate = v_mean / car.wheelbase_m * np.tan(steer_to_wheel_angle(steer[:, i], car))
        mid = yaw + 0.5 * yaw_rate * dt
        x = x + v_mean * np.cos(mid) * dt
        y = y + v_mean * np.sin(mid) * dt
        yaw = yaw + yaw_rate * dt
        v = v_new
        out[:, i + 1, 0], out[:, i + 1, 1] = x, y
    return out  # (B, 11, 2) car frame, metres


def future_controls(
    steer: np.ndarray, motor: np.ndarray, stride: int = STRIDE
) -> tuple[np.ndarray, np.ndarray]:
    """The recorded next 10 steer and motor values of every frame: (N, 10) each.

    Frame t gets the values at its moment's target frames, t + k * stride for k = 1..10
    (`multinet.moments.target_frames`). Near the end of a run, where the recording stops, the
    last value is held, so every frame still has a path.
    """
    n = len(steer)
    idx = np.minimum(target_frames(np.arange(n), stride), n - 1)  # (N, 10)
    return np.asarray(steer)[idx], np.asarray(motor)[idx]  # (N, 10), (N, 10)


def split_prediction(pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 20) outputs -> steer (..., 10) and motor (..., 10), the order the networks emit."""
    pred = np.asarray(pred)
    if pred.shape[-1] != 2 * N_STEPS:
        raise ValueError(f"predictions must have {2 * N_STEPS} values per moment, got {pred.shape}")
    return pred[..., :N_STEPS], pred[..., N_STEPS:]


def image_strips(
    paths: np.ndarray, camera: CameraParams, side: Side = "left"
) -> tuple[np.ndarray, np.ndarray]:
    """Ground paths (B, P, 2) -> pixel strips: points (B, P, 2) and a visibility mask (B, P).

    Points behind the camera are masked out (their pixels are NaN); the rest may fall outside
    the image, where the viewer clips them.
    """
    b, p, _ = paths.shape
    uv, ok = project_to_image(paths.reshape(b * p, 2), camera, side)  # (B*P, 2), (B*P,)
    return uv.reshape(b, p, 2), ok.reshape(b, p)


__all__ = [
    "GT_COLOR",
    "MODEL_COLORS",
    "N_STEPS",
    "STRIDE",
    "RunGeometry",
    "future_controls",
    "image_strips",
    "predict_paths",
    "run_geometry",
    "series_color",
    "split_prediction",
]
