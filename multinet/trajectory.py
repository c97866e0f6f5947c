"""From 10 steer and 10 motor values to a path on the ground, and from the ground to the image.

One kinematic model serves everything: the simulator's vehicle steps with `bicycle_step`, and
the viewer draws a moment's predicted and ground-truth trajectories with `predict_paths` (the
same bicycle over many moments at once; `predict_path` is one moment) and `image_strips` /
`project_to_image`. So what the viewer shows is what the simulated car would have done. The
recorded future controls of every frame (`future_controls`), the car and camera of a run
(`run_geometry`), car-frame -> world (`to_world`) and whole-run dead reckoning (`dead_reckon`)
are here too, so Rerun, viser and the live drive draw with one model.

Frames: the car frame has x forward, y left, z up, in metres, origin on the ground under the
middle of the stereo pair. Image coordinates are pixels, u to the right, v down, with pixel
(i, j)'s centre at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal, Protocol

import numpy as np

from multinet.moments import target_frames

Side = Literal["left", "right"]
FRAME_DT = 1 / 30  # seconds between frames: the paper's (and the simulator's) 30 Hz
MAX_IMAGE_SIDE = 8192  # pixels, as a run's frames are capped (run_layout.MAX_SIDE)


class ParamsError(ValueError):
    """Car or camera parameters that make no physical sense; the message names the field."""


def _from_attrs(cls: type, attrs: Mapping[str, Any]) -> Any:
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(attrs) - names)
    if unknown:
        raise ParamsError(f"{cls.__name__}: unknown field(s) {unknown}; known: {sorted(names)}")
    try:
        values = {k: type(getattr(cls, k, 0.0))(v) for k, v in attrs.items()}
    except OverflowError as e:  # int(inf): JSON's 1e999 decodes to inf
        raise ParamsError(f"{cls.__name__}: a value out of range ({e})") from None
    return cls(**values)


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
        if not (self.width <= MAX_IMAGE_SIDE and self.height <= MAX_IMAGE_SIDE):
            raise ParamsError(f"CameraParams: image {self.width}x{self.height} is too large "
                              f"(at most {MAX_IMAGE_SIDE} a side)")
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


def predict_paths(
    steer: np.ndarray, motor: np.ndarray, *, car: CarParams, dt: float
) -> np.ndarray:
    """`predict_path` for B moments at once: (B, K) x 2 -> (B, K + 1, 2) car-frame metres.

    The same kinematic bicycle as `bicycle_step`, step for step (tests check it against
    `predict_path`), over arrays: a 10,000-frame export needs tens of thousands of paths and
    the scalar version costs about 250 us each. speed0 is the first motor value's target speed.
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
    return out  # (B, K + 1, 2) car frame, metres


def predicted_path(prediction: np.ndarray | None, speed: float, car: CarParams,
                   dt: float = FRAME_DT) -> np.ndarray | None:
    """A model's 20 outputs (10 steer, 10 motor) -> (11, 2) car-frame metres from this speed.

    The live drive's path: the car's actual speed now, not the first motor value's target.
    """
    if prediction is None:
        return None
    return predict_path(prediction[:10], prediction[10:], car=car, dt=dt, speed0=speed)


def future_controls(
    steer: np.ndarray, motor: np.ndarray, stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """The recorded next 10 steer and motor values of every frame: (N, 10) each.

    Frame t gets the values at its moment's target frames, t + k * stride for k = 1..10
    (`multinet.moments.target_frames`). Near the end of a run, where the recording stops, the
    last value is held, so every frame still has a path.
    """
    n = len(steer)
    idx = np.minimum(target_frames(np.arange(n), stride), n - 1)  # (N, 10)
    return np.asarray(steer)[idx], np.asarray(motor)[idx]  # (N, 10), (N, 10)


def to_world(paths: np.ndarray, pose: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """Car-frame points (..., 2) -> world (..., 2) for the car at pose (x, y, yaw)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    x, y = np.asarray(paths)[..., 0], np.asarray(paths)[..., 1]
    return np.stack([pose[0] + c * x - s * y, pose[1] + s * x + c * y], axis=-1)


class _RunLike(Protocol):
    attrs: Mapping[str, Any]
    width: int
    height: int
    frame_rate: float
    path: Any


@dataclass(frozen=True)
class RunGeometry:
    """The car and camera a run was recorded with, and the time between a moment's values."""

    car: CarParams
    camera: CameraParams
    dt: float  # seconds between successive steer/motor values of a moment (stride frames)
    stride: int = 1

    @property
    def frame_dt(self) -> float:
        """Seconds between two frames of the run."""
        return self.dt / self.stride


def run_geometry(run: _RunLike, stride: int = 1) -> RunGeometry:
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
        raise ParamsError(f"{getattr(run.path, 'name', run.path)}: bad car/camera attributes "
                          f"({e})") from None
    return RunGeometry(car or CarParams(), camera, stride / run.frame_rate, stride)


def dead_reckon(steer: np.ndarray, motor: np.ndarray, geometry: RunGeometry) -> np.ndarray:
    """Poses (N, 3) x, y, yaw from recorded controls alone, for runs without `sim/pose`.

    The bicycle is integrated over the whole run as one long path, one frame per step, so a
    recorded run still gets a car that moves; drift does not matter for looking at one
    moment's paths. The heading is held through stops.
    """
    n = len(steer)
    xy = predict_paths(np.asarray(steer)[None, :], np.asarray(motor)[None, :],
                       car=geometry.car, dt=geometry.frame_dt)[0]  # (N + 1, 2)
    d = np.diff(xy, axis=0)  # (N, 2)
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    moving = np.hypot(d[:, 0], d[:, 1]) > 1e-9
    if not moving.any():
        yaw = np.zeros(n)
    else:
        idx = np.where(moving, np.arange(n), -1)
        idx = np.maximum.accumulate(idx)
        idx[idx < 0] = int(np.flatnonzero(moving)[0])
        yaw = yaw[idx]
    return np.column_stack([xy[:-1], yaw])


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


DRAWN_SCALES = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)  # a drawn path's lengths, x this at most 8


def drawn_length_px(uv: np.ndarray, ok: np.ndarray, camera: CameraParams) -> np.ndarray:
    """Pixel strips (B, P, 2) with their masks (B, P) -> each strip's length on the image (B,),
    px: the segments between consecutive points that are both in front and inside the image
    (the first points, under the car, fall below the image's bottom edge)."""
    inside = ok & (uv[..., 0] >= 0) & (uv[..., 0] <= camera.width) & (uv[..., 1] >= 0) \
        & (uv[..., 1] <= camera.height)
    seg = np.linalg.norm(np.diff(np.nan_to_num(uv), axis=1), axis=-1)  # (B, P-1)
    return np.where(inside[:, 1:] & inside[:, :-1], seg, 0.0).sum(axis=1)


def drawn_scale(paths: np.ndarray, camera: CameraParams, min_px: float,
                side: Side = "left") -> float:
    """How much to stretch ground paths (B, P, 2) so the longest is drawn at least `min_px`
    long in the image: 1 when it already is, else the smallest of DRAWN_SCALES that reaches it
    (the last one at most; 1 for a car at a standstill). On a slow moment 10 steps cover
    centimetres, a ~15 px stub on the camera image; stretched (and said so), its shape reads.
    Every point's distance from the car grows by the same factor: the shape is kept."""
    if min_px <= 0 or not len(paths):
        return 1.0
    length = 0.0
    for scale in DRAWN_SCALES:
        uv, ok = image_strips(paths * scale, camera, side)
        length = float(drawn_length_px(uv, ok, camera).max())
        if length >= min_px:
            return scale
    return DRAWN_SCALES[-1] if length > 0 else 1.0  # a car at a standstill has no path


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
    "FRAME_DT",
    "CameraParams",
    "CarParams",
    "ParamsError",
    "RunGeometry",
    "bicycle_step",
    "dead_reckon",
    "drawn_length_px",
    "drawn_scale",
    "future_controls",
    "image_strips",
    "motor_to_speed",
    "pixel_rays",
    "predict_path",
    "predict_paths",
    "predicted_path",
    "project_to_image",
    "run_geometry",
    "speed_to_motor",
    "steer_to_wheel_angle",
    "to_world",
    "wheel_angle_to_steer",
]
