"""From 10 steer and 10 motor values to a path on the ground, and from the ground to the image.

One kinematic model serves everything: the simulator's vehicle steps with `bicycle_step`, and
the viewer draws a moment's predicted and ground-truth trajectories with `predict_path` and
`project_to_image`. So what the viewer shows is what the simulated car would have done.

Frames: the car frame has x forward, y left, z up, in metres, origin on the ground under the
middle of the stereo pair. Image coordinates are pixels, u to the right, v down, with pixel
(i, j)'s centre at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import numpy as np

Side = Literal["left", "right"]


class ParamsError(ValueError):
    """Car or camera parameters that make no physical sense; the message names the field."""


def _from_attrs(cls: type, attrs: Mapping[str, Any]) -> Any:
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(attrs) - names)
    if unknown:
        raise ParamsError(f"{cls.__name__}: unknown field(s) {unknown}; known: {sorted(names)}")
    return cls(**{k: type(getattr(cls, k, 0.0))(v) for k, v in attrs.items()})


@dataclass(frozen=True)
class CarParams:
    """A 1:10 model car like the paper's; stored as the run attribute `car`."""

    wheelbase_m: float = 0.3  # 1:10 scale cars have 0.26-0.33 m
    max_steer_deg: float = 25.0  # wheel angle at steer 0 (left) and 1 (right)
    max_speed_mps: float = 9.0  # target speed at motor 1; motor 0 is the same speed in reverse
    speed_lag_s: float = 0.3  # time constant of the first-order lag from target to actual speed
    length_m: float = 0.45
    width_m: float = 0.25

    def __post_init__(self) -> None:
        for name in ("wheelbase_m", "max_speed_mps", "length_m", "width_m"):
            if not getattr(self, name) > 0:
                raise ParamsError(f"CarParams.{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.max_steer_deg < 80:
            raise ParamsError(
                f"CarParams.max_steer_deg must be in (0, 80), got {self.max_steer_deg}"
            )
        if self.speed_lag_s < 0:
            raise ParamsError(f"CarParams.speed_lag_s must be >= 0, got {self.speed_lag_s}")

    def to_attrs(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_attrs(cls, attrs: Mapping[str, Any]) -> CarParams:
        return _from_attrs(cls, attrs)


@dataclass(frozen=True)
class CameraParams:
    """The stereo camera (a ZED-like pair, low on the car); stored as the run attribute `camera`."""

    baseline_m: float = 0.12  # distance between the left and right optical centres
    height_m: float = 0.2  # optical centres above the ground
    hfov_deg: float = 90.0  # wide, as a ZED camera: the path edges are in view close to the car
    pitch_deg: float = 10.0  # downward tilt: the horizon in the upper third, more ground in view
    forward_m: float = 0.0  # optical centres ahead of the car frame's origin
    width: int = 168
    height: int = 94

    def __post_init__(self) -> None:
        if not 10 <= self.hfov_deg <= 170:
            raise ParamsError(f"CameraParams.hfov_deg must be in [10, 170], got {self.hfov_deg}")
        if not -45 <= self.pitch_deg <= 45:
            raise ParamsError(f"CameraParams.pitch_deg must be in [-45, 45], got {self.pitch_deg}")
        if not (self.width >= 8 and self.height >= 8):
            raise ParamsError(f"CameraParams: image {self.width}x{self.height} is too small")
        if not self.height_m > 0:
            raise ParamsError(f"CameraParams.height_m must be positive, got {self.height_m}")

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (square pixels)."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)

    def position(self, side: Side) -> np.ndarray:
        """The optical centre of one camera in the car frame, metres (3,)."""
        if side not in ("left", "right"):
            raise ParamsError(f"camera side must be 'left' or 'right', not {side!r}")
        y = self.baseline_m / 2 if side == "left" else -self.baseline_m / 2
        return np.array([self.forward_m, y, self.height_m])

    def axes(self) -> np.ndarray:
        """Rows: the camera's right, down and forward axes in the car frame (3, 3)."""
        p = math.radians(self.pitch_deg)
        right = [0.0, -1.0, 0.0]
        down = [-math.sin(p), 0.0, -math.cos(p)]
        forward = [math.cos(p), 0.0, -math.sin(p)]
        return np.array([right, down, forward])

    def to_attrs(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_attrs(cls, attrs: Mapping[str, Any]) -> CameraParams:
        return _from_attrs(cls, attrs)


def _clip01(value: Any) -> Any:
    """Clip to [0, 1]; floats stay floats (np.clip costs ~10 us a scalar: too much per frame)."""
    if isinstance(value, (float, int)):
        return min(max(float(value), 0.0), 1.0)
    return np.clip(value, 0.0, 1.0)


def steer_to_wheel_angle(steer: float | np.ndarray, car: CarParams | None = None) -> Any:
    """Steer in [0, 1] -> front wheel angle in radians, positive to the left (car frame's +y).

    0.5 is straight, 0 full left (+max_steer_deg), 1 full right (-max_steer_deg).
    """
    car = car or CarParams()
    s = _clip01(steer)
    return (0.5 - s) * 2.0 * math.radians(car.max_steer_deg)


def wheel_angle_to_steer(angle: float | np.ndarray, car: CarParams | None = None) -> Any:
    """The inverse of `steer_to_wheel_angle`, clipped to [0, 1]."""
    car = car or CarParams()
    return _clip01(0.5 - angle / (2.0 * math.radians(car.max_steer_deg)))


def motor_to_speed(motor: float | np.ndarray, car: CarParams | None = None) -> Any:
    """Motor in [0, 1] -> target speed in m/s: 0.5 stop, 1 max_speed_mps, 0 full reverse."""
    car = car or CarParams()
    return (_clip01(motor) - 0.5) * 2.0 * car.max_speed_mps


def speed_to_motor(speed: float | np.ndarray, car: CarParams | None = None) -> Any:
    """The inverse of `motor_to_speed`, clipped to [0, 1]."""
    car = car or CarParams()
    return _clip01(0.5 + speed / (2.0 * car.max_speed_mps))


def bicycle_step(
    state: np.ndarray, steer: float, motor: float, *, car: CarParams, dt: float
) -> np.ndarray:
    """One step of the kinematic bicycle: state (x, y, yaw, speed) -> the state dt later.

    The speed follows the motor's target speed with a first-order lag (time constant
    car.speed_lag_s, integrated exactly over dt); position and yaw advance with the mean speed
    of the step, about the rear axle's heading.
    """
    x, y, yaw, v = (float(s) for s in state)
    target = float(motor_to_speed(motor, car))
    alpha = 1.0 if car.speed_lag_s == 0 else 1.0 - math.exp(-dt / car.speed_lag_s)
    v_new = v + (target - v) * alpha
    v_mean = 0.5 * (v + v_new)
    yaw_rate = v_mean / car.wheelbase_m * math.tan(float(steer_to_wheel_angle(steer, car)))
    mid = yaw + 0.5 * yaw_rate * dt
    return np.array(
        [
            x + v_mean * math.cos(mid) * dt,
            y + v_mean * math.sin(mid) * dt,
            yaw + yaw_rate * dt,
            v_new,
        ]
    )


def predict_path(
    steer: np.ndarray,
    motor: np.ndarray,
    *,
    car: CarParams | None = None,
    dt: float = 1 / 30,
    speed0: float | None = None,
) -> np.ndarray:
    """10 steer and 10 motor values -> where the car goes: (11, 2) xy in the car frame, metres.

    Row 0 is the origin (the car now); row k the position after k steps of dt. dt is the time
    between the moment's values (1/30 s times the moment's stride). speed0 is the speed now;
    None takes the first motor value's target speed (as if the car had been driving steadily).
    """
    car = car or CarParams()
    steer, motor = np.asarray(steer, dtype=np.float64), np.asarray(motor, dtype=np.float64)
    if steer.shape != motor.shape or steer.ndim != 1:
        raise ValueError(
            f"steer and motor must be 1-D of one length, got {steer.shape}, {motor.shape}"
        )
    v0 = float(motor_to_speed(motor[0], car)) if speed0 is None else float(speed0)
    state = np.array([0.0, 0.0, 0.0, v0])
    out = np.zeros((steer.size + 1, 2))
    for k in range(steer.size):
        state = bicycle_step(state, steer[k], motor[k], car=car, dt=dt)
        out[k + 1] = state[:2]
    return out  # (11, 2)


def project_to_image(
    points: np.ndarray, camera: CameraParams | None = None, side: Side = "left"
) -> tuple[np.ndarray, np.ndarray]:
    """Car-frame points (K, 3), or ground points (K, 2) at z = 0 -> pixels (K, 2) and a mask (K,).

    The mask is False for points behind (or level with) the camera; their pixels are NaN. Points
    in front but outside the image get pixel coordinates outside [0, width) x [0, height).
    """
    camera = camera or CameraParams()
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points must be (K, 2) or (K, 3), got {p.shape}")
    if p.shape[1] == 2:
        p = np.concatenate([p, np.zeros((p.shape[0], 1))], axis=1)  # (K, 3) on the ground
    rel = p - camera.position(side)  # (K, 3)
    cam = rel @ camera.axes().T  # (K, 3): right, down, forward
    ok = cam[:, 2] > 1e-6
    f = camera.focal_px
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.width / 2 + f * cam[:, 0] / cam[:, 2]
        v = camera.height / 2 + f * cam[:, 1] / cam[:, 2]
    uv = np.stack([u, v], axis=1)  # (K, 2)
    uv[~ok] = np.nan
    return uv, ok


def pixel_rays(camera: CameraParams | None = None, side: Side = "left") -> np.ndarray:
    """Unit ray directions in the car frame through every pixel centre: (height, width, 3)."""
    camera = camera or CameraParams()
    f = camera.focal_px
    u = (np.arange(camera.width) + 0.5 - camera.width / 2) / f  # (W,)
    v = (np.arange(camera.height) + 0.5 - camera.height / 2) / f  # (H,)
    uu, vv = np.meshgrid(u, v)  # (H, W)
    cam = np.stack([uu, vv, np.ones_like(uu)], axis=-1)  # (H, W, 3) right, down, forward
    rays = cam @ camera.axes()  # (H, W, 3) in the car frame
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


__all__ = [
    "CameraParams",
    "CarParams",
    "ParamsError",
    "bicycle_step",
    "motor_to_speed",
    "pixel_rays",
    "predict_path",
    "project_to_image",
    "speed_to_motor",
    "steer_to_wheel_angle",
    "wheel_angle_to_steer",
]
