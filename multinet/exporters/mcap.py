"""A run -> one `.mcap` file (ros2 profile, CDR) with Foxglove's well-known schemas.

Foxglove opens it as it is, the `mcap` Python reader (with `mcap_ros2`'s decoder) and rosbags'
reader read it, and `multinet-view import rosbag FILE.mcap` brings the same run back:

- `/camera/left/image/compressed`, `/camera/right/image/compressed`:
  `foxglove_msgs/msg/CompressedImage`, the stored JPEG bytes, `timestamp` = capture time;
- `/controls`: `multinet_msgs/msg/Controls`, `steer` and `motor` as float32 in DonkeyCar's and
  ROS's [-1, 1] (2 x the run's value - 1);
- `/mode/behavioral`, `/mode/operation`: `std_msgs/msg/String`, the mode's name at each change
  (behavioral: the effective labels);
- `/camera/left/calibration`, `/camera/right/calibration`: `foxglove_msgs/msg/CameraCalibration`
  (the run's pinhole camera, multinet/trajectory.py's CameraParams), so Foxglove's image panel
  can draw 3D markers on the frames;
- `/transform/car`: `foxglove_msgs/msg/FrameTransform` per frame, the car (`base_link`) in the
  world (`world`: the simulator's pose, else the recorded controls dead-reckoned);
  `/transform/cameras`: the two optical frames on the car (once, at the first frame);
- `/model/<name>/path` (only with models): `foxglove_msgs/msg/PosesInFrame`, the path a model's
  10 predicted values drive from each moment, in the car frame (`base_link`: x forward, y left,
  metres).

Only the schemas of channels written are in the file: no empty channel.

Every message's log time is the frame's capture time (the run's own timestamps). The run's
identity and the value mapping are in the file's metadata record `multinet`.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from multinet.exporters.common import (
    CONTROL_RANGE,
    CONTROL_UNITS,
    ExportError,
    ExportRequest,
    RunContent,
    atomic_output,
    one_run,
    to_peer,
)
from multinet.modes import to_segments
from multinet.predict import split_prediction
from multinet.runs import CAMERAS, Run
from multinet.trajectory import (
    CameraParams,
    RunGeometry,
    dead_reckon,
    predict_paths,
    run_geometry,
)

SEP = "=" * 80
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
IMAGE = "foxglove_msgs/msg/CompressedImage"
CONTROLS = "multinet_msgs/msg/Controls"
STRING = "std_msgs/msg/String"
POSES = "foxglove_msgs/msg/PosesInFrame"
CALIBRATION = "foxglove_msgs/msg/CameraCalibration"
TRANSFORM = "foxglove_msgs/msg/FrameTransform"
# ROS 2 message definitions (the concatenated form ROS 2 bags and MCAP files carry)
SCHEMAS = {
    IMAGE: f"builtin_interfaces/Time timestamp\nstring frame_id\nuint8[] data\nstring format\n"
           f"{SEP}\n{TIME}",
    CONTROLS: f"# steer: -1 full left, 1 full right; motor: -1 full reverse, 0 stop, 1 full\n"
              f"builtin_interfaces/Time timestamp\nfloat32 steer\nfloat32 motor\n{SEP}\n{TIME}",
    STRING: "string data\n",
    POSES: f"builtin_interfaces/Time timestamp\nstring frame_id\ngeometry_msgs/Pose[] poses\n"
           f"{SEP}\n{TIME}{SEP}\nMSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n"
           f"{SEP}\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
           f"{SEP}\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\n"
           f"float64 w 1\n",
    CALIBRATION: f"builtin_interfaces/Time timestamp\nstring frame_id\nuint32 width\n"
                 f"uint32 height\nstring distortion_model\nfloat64[] d\nfloat64[9] k\n"
                 f"float64[9] r\nfloat64[12] p\n{SEP}\n{TIME}",
    TRANSFORM: f"builtin_interfaces/Time timestamp\nstring parent_frame_id\n"
               f"string child_frame_id\ngeometry_msgs/Vector3 translation\n"
               f"geometry_msgs/Quaternion rotation\n{SEP}\n{TIME}"
               f"{SEP}\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
               f"{SEP}\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\n"
               f"float64 w 1\n",
}
CONTROLS_TOPIC = "/controls"
CAR_FRAME, WORLD_FRAME = "base_link", "world"
CAR_TRANSFORM_TOPIC, CAMERA_TRANSFORM_TOPIC = "/transform/car", "/transform/cameras"


def calibration_topic(side: str) -> str:
    return f"/camera/{side}/calibration"


def camera_frame(side: str) -> str:
    """The optical frame of one camera: +x right in the image, +y down, +z forward."""
    return f"camera_{side}"


def image_topic(side: str) -> str:
    return f"/camera/{side}/image/compressed"


def path_topic(model: str) -> str:
    """A model's path topic; ROS names allow letters, digits and '_' in a part."""
    part = re.sub(r"[^A-Za-z0-9_]", "_", model)
    return f"/model/{part if part[:1].isalpha() else 'm_' + part}/path"


def _writer(f: Any) -> Any:
    """mcap-ros2-support's writer, chunks LZ4-compressed: JPEG frames barely shrink (the
    930-frame sample run: 3.46 MB with LZ4, 3.30 MB with zstd), and zstd took a sixth of the
    export's time in a profile; every MCAP reader here reads LZ4."""
    try:
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer
    except ImportError:
        raise ExportError("writing .mcap files needs mcap-ros2-support: "
                          "pip install 'multinet-view[import]'") from None
    return Writer(f, compression=CompressionType.LZ4)


def _time(ns: int) -> dict[str, int]:
    return {"sec": int(ns // 10**9), "nanosec": int(ns % 10**9)}


def _mode_changes(values: np.ndarray, names: tuple[str, ...]) -> list[tuple[int, str]]:
    return [(s.start, names[s.value]) for s in to_segments(values)]


def _paths(run: Run, pred: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """(moments, (F, 11, 2) car-frame paths) of one model's predictions."""
    moments = np.flatnonzero(np.isfinite(pred).all(axis=1))
    steer, motor = split_prediction(pred[moments])
    geo = run_geometry(run, stride)
    return moments, predict_paths(steer, motor, car=geo.car, dt=geo.dt)


def export(request: ExportRequest) -> Path:
    """Write runs[0] (and its predictions) to request.out (.mcap); returns the path."""
    run_path = one_run(request, "an .mcap export")
    out = Path(request.out)
    if out.suffix != ".mcap":
        raise ExportError(f"--out must be an .mcap file, not {out}")
    with Run(run_path) as run:
        content = RunContent.of(run)
        ns = content.nanoseconds(str(run_path))
        steer, motor = to_peer(content.steer), to_peer(content.motor)
        paths = {name: _paths(run, np.asarray(p, np.float64), request.stride)
                 for name, p in request.predictions.items()}
        geometry = run_geometry(run, request.stride)
        poses = _car_poses(run, geometry)
        with atomic_output(out, overwrite=request.overwrite) as tmp, open(tmp, "wb") as f:
            w = _writer(f)
            used = [n for n in SCHEMAS if n != POSES or paths]  # no schema without a channel
            schemas = {name: w.register_msgdef(name, SCHEMAS[name]) for name in used}
            if len(run):
                _write_camera_frames(w, schemas, geometry.camera, int(ns[0]))
            w.add_metadata("multinet", {
                "run": content.name, "run_id": content.run_id, "frames": str(len(run)),
                "stereo": str(content.stereo).lower(),
                "controls": json.dumps({"range": {k: list(CONTROL_RANGE) for k in CONTROL_UNITS},
                                        "units": CONTROL_UNITS}),
                "modes": json.dumps({"behavioral": list(content.behavioral_names),
                                     "operation": list(content.operation_names)}),
                "models": ",".join(request.predictions)})
            changes = _changes_by_frame(content)
            by_frame = {name: dict(zip(moments.tolist(), xy, strict=True))
                        for name, (moments, xy) in paths.items()}
            n = len(run)
            for i in range(n):  # in time order: readers need not sort
                t = int(ns[i])
                for lane, name in changes.get(i, []):
                    w.write_message(f"/mode/{lane}", schemas[STRING], {"data": name},
                                    log_time=t, publish_time=t)
                for model, at in by_frame.items():
                    if i in at:
                        w.write_message(path_topic(model), schemas[POSES], _poses(at[i], t),
                                        log_time=t, publish_time=t)
                for side in CAMERAS:
                    w.write_message(image_topic(side), schemas[IMAGE], {
                        "timestamp": _time(t), "frame_id": camera_frame(side),
                        "data": run.jpeg(i, side), "format": "jpeg"}, log_time=t, publish_time=t)
                w.write_message(CAR_TRANSFORM_TOPIC, schemas[TRANSFORM],
                                _transform(t, WORLD_FRAME, CAR_FRAME,
                                           (poses[i, 0], poses[i, 1], 0.0), _yaw(poses[i, 2])),
                                log_time=t, publish_time=t)
                w.write_message(CONTROLS_TOPIC, schemas[CONTROLS], {
                    "timestamp": _time(t), "steer": float(steer[i]),
                    "motor": float(motor[i])}, log_time=t, publish_time=t)
                if i % 64 == 0 or i == n - 1:
                    request.tick((i + 1) / n)
            w.finish()
    return out


def _changes_by_frame(content: RunContent) -> dict[int, list[tuple[str, str]]]:
    """frame -> [(lane, mode name)] where a mode lane changes (and at frame 0)."""
    out: dict[int, list[tuple[str, str]]] = {}
    for lane, values, names in (("behavioral", content.behavioral, content.behavioral_names),
                                ("operation", content.operation, content.operation_names)):
        for start, name in _mode_changes(values, names):
            out.setdefault(start, []).append((lane, name))
    return out


def _car_poses(run: Run, geometry: RunGeometry) -> np.ndarray:
    """(N, 3) x, y, yaw of the car in the world: the simulator's, else dead-reckoned (as the
    viser view places the car)."""
    pose = run.dataset("sim/pose")
    if pose is not None:
        return np.asarray(pose, np.float64)[:, :3]
    return dead_reckon(np.asarray(run.steer), np.asarray(run.motor), geometry)


def _yaw(yaw: float) -> tuple[float, float, float, float]:
    """A rotation about z as a quaternion (x, y, z, w)."""
    return 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)


def _quaternion(m: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix (3, 3) as a unit quaternion (x, y, z, w), by its largest component."""
    tr = float(np.trace(m))
    if tr > 0:
        s = 2 * math.sqrt(tr + 1)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        k = int(np.argmax(np.diag(m)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2 * math.sqrt(1 + m[k, k] - m[i, i] - m[j, j])
        q_ = [0.0, 0.0, 0.0]
        q_[k], q_[i], q_[j] = s / 4, (m[i, k] + m[k, i]) / s, (m[j, k] + m[k, j]) / s
        q = (*q_, (m[j, i] - m[i, j]) / s)
    return tuple(float(v) for v in q)  # type: ignore[return-value]


def _transform(t: int, parent: str, child: str, xyz: tuple[float, float, float],
               q: tuple[float, float, float, float]) -> dict[str, Any]:
    return {"timestamp": _time(t), "parent_frame_id": parent, "child_frame_id": child,
            "translation": dict(zip("xyz", map(float, xyz), strict=True)),
            "rotation": dict(zip("xyzw", map(float, q), strict=True))}


def calibration(camera: CameraParams, side: str, t: int) -> dict[str, Any]:
    """One camera's pinhole model as a CameraCalibration message: the projection
    multinet.trajectory.project_to_image makes (square pixels, centre principal point, no
    distortion). Each camera projects points of its own optical frame, whose place on the car
    is its FrameTransform, so P's Tx is 0 for both (the baseline is in the transforms)."""
    f, cx, cy = camera.focal_px, camera.width / 2, camera.height / 2
    return {"timestamp": _time(t), "frame_id": camera_frame(side), "width": camera.width,
            "height": camera.height, "distortion_model": "plumb_bob", "d": [0.0] * 5,
            "k": [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]}


def _write_camera_frames(w: Any, schemas: dict[str, Any], camera: CameraParams, t: int) -> None:
    """Each camera's calibration and its optical frame on the car, once, at the first frame."""
    rotation = _quaternion(camera.axes().T)  # columns: the optical x, y, z in the car frame
    for side in CAMERAS:
        w.write_message(calibration_topic(side), schemas[CALIBRATION],
                        calibration(camera, side, t), log_time=t, publish_time=t)
        w.write_message(CAMERA_TRANSFORM_TOPIC, schemas[TRANSFORM],
                        _transform(t, CAR_FRAME, camera_frame(side),
                                   tuple(camera.position(side)), rotation),
                        log_time=t, publish_time=t)


def _poses(xy: np.ndarray, t: int) -> dict[str, Any]:
    """One path (P, 2) metres in the car frame as a PosesInFrame message."""
    return {"timestamp": _time(t), "frame_id": CAR_FRAME, "poses": [
        {"position": {"x": float(x), "y": float(y), "z": 0.0},
         "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}} for x, y in xy]}


__all__ = ["CALIBRATION", "CAMERA_TRANSFORM_TOPIC", "CAR_TRANSFORM_TOPIC", "CONTROLS",
           "CONTROLS_TOPIC", "IMAGE", "POSES", "SCHEMAS", "TRANSFORM", "calibration",
           "calibration_topic", "export", "image_topic", "path_topic"]
