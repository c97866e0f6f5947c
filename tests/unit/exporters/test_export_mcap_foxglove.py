"""`export mcap` as Foxglove places it (issue 26): a CameraCalibration per camera, FrameTransforms
(the car in the world, the cameras on the car), the predicted paths only when models are given,
no channel without messages. Read with the `mcap` library (mcap_ros2's decoder) and checked
against Foxglove's own schemas (`foxglove-schemas-protobuf`, Foxglove's published package): every
field of every foxglove_msgs message sets the Foxglove message of that name, with its type."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from multinet.exporters import ExportRequest
from multinet.exporters import mcap as mcap_export
from multinet.predict import split_prediction
from multinet.runs import Run
from multinet.trajectory import future_controls, project_to_image, run_geometry

foxglove = pytest.importorskip("foxglove_schemas_protobuf", reason="the dev extra has it")


def _read(path: Path) -> tuple[Any, list[tuple[str, str, Any, int]]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        out = [(channel.topic, schema.name, msg, message.log_time) for schema, channel, message, msg
               in reader.iter_decoded_messages()]
    return summary, out


def _export(run: Path, out: Path, predictions: dict | None = None) -> Path:
    return mcap_export.export(ExportRequest((run,), out, predictions=predictions or {}))


@pytest.fixture(scope="module")
def plain(sim_runs, tmp_path_factory) -> tuple[Any, list]:
    return _read(_export(sim_runs[0], tmp_path_factory.mktemp("mcap") / "plain.mcap"))


@pytest.fixture(scope="module")
def with_model(sim_runs, tmp_path_factory) -> tuple[Any, list]:
    with Run(sim_runs[0]) as run:  # a "model" that predicts the recorded future exactly
        steer, motor = future_controls(np.asarray(run.steer), np.asarray(run.motor))
    pred = np.concatenate([steer, motor], axis=1)
    pred[::2] = np.nan  # moments without a prediction
    return _read(_export(sim_runs[0], tmp_path_factory.mktemp("mcap") / "m.mcap",
                         {"future": pred}))


def test_no_empty_channel_and_no_unused_schema(plain, with_model) -> None:
    for summary, _messages in (plain, with_model):
        counts = summary.statistics.channel_message_counts
        assert all(counts.get(c, 0) > 0 for c in summary.channels), counts
        used = {summary.channels[c].schema_id for c in summary.channels}
        assert set(summary.schemas) == used
    names = {s.name for s in plain[0].schemas.values()}
    assert mcap_export.POSES not in names
    assert mcap_export.POSES in {s.name for s in with_model[0].schemas.values()}
    assert {"/camera/left/calibration", "/camera/right/calibration", "/transform/car",
            "/transform/cameras"} <= {t for t, *_ in plain[1]}


def _to_foxglove(value: Any, message: Any) -> None:
    """Set every field of the Foxglove protobuf `message` from our decoded ROS 2 message;
    a field Foxglove has that ours lacks, or a value of the wrong type, raises."""
    for field in message.DESCRIPTOR.fields:
        ours = getattr(value, field.name.lower())
        if field.message_type is not None and field.message_type.full_name == \
                "google.protobuf.Timestamp":
            message.timestamp.seconds, message.timestamp.nanos = ours.sec, ours.nanosec
        elif field.message_type is not None and field.is_repeated:
            for item in ours:
                _to_foxglove(item, getattr(message, field.name).add())
        elif field.message_type is not None:
            _to_foxglove(ours, getattr(message, field.name))
        elif field.is_repeated:
            getattr(message, field.name).extend(list(ours))
        else:
            setattr(message, field.name, ours)


def test_every_foxglove_message_fits_foxglove_schemas(plain, with_model) -> None:
    import importlib

    checked = set()
    for _, messages in (plain, with_model):
        for _topic, schema, msg, _ in messages:
            if not schema.startswith("foxglove_msgs/msg/"):
                continue
            name = schema.rsplit("/", 1)[1]
            cls = getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)
            ours = {s for s in msg.__slots__} if hasattr(msg, "__slots__") else set(vars(msg))
            theirs = {f.name.lower() for f in cls.DESCRIPTOR.fields}
            assert theirs == ours, (name, theirs ^ ours)
            _to_foxglove(msg, cls())
            checked.add(name)
    assert checked == {"CompressedImage", "CameraCalibration", "FrameTransform", "PosesInFrame"}


def _rotation(q: Any) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_calibration_and_camera_frames_project_as_the_paths_are_drawn(sim_runs, plain) -> None:
    """A car-frame ground point taken through the file's transform and K lands where
    multinet.trajectory.project_to_image puts it on the frame (the page's path overlay)."""
    with Run(sim_runs[0]) as run:
        camera = run_geometry(run).camera
    _, messages = plain
    cal = {m.frame_id: m for t, _, m, _ in messages if t.endswith("/calibration")}
    tf = {m.child_frame_id: m for t, _, m, _ in messages if t == "/transform/cameras"}
    points = np.array([[2.0, 0.3, 0.0], [1.0, -0.4, 0.0], [4.0, 0.0, 0.0]])
    for side in ("left", "right"):
        frame = f"camera_{side}"
        t, r = tf[frame].translation, _rotation(tf[frame].rotation)
        assert tf[frame].parent_frame_id == "base_link"
        in_cam = (points - [t.x, t.y, t.z]) @ r  # R^T (p - t), row-wise
        k = np.asarray(cal[frame].k).reshape(3, 3)
        uvw = in_cam @ k.T
        uv = uvw[:, :2] / uvw[:, 2:]
        want, ok = project_to_image(points, camera, side)
        assert ok.all()
        np.testing.assert_allclose(uv, want, atol=1e-9)
        assert (cal[frame].width, cal[frame].height) == (camera.width, camera.height)


def _car(messages: list) -> list:
    return [(m, log) for t, _, m, log in messages if t == "/transform/car"]


def _check_car(car: list, pose: np.ndarray, ns: np.ndarray) -> None:
    assert len(car) == len(pose)
    for k, (m, log) in enumerate(car):
        assert (m.parent_frame_id, m.child_frame_id) == ("world", "base_link")
        assert log == ns[k]
        assert (m.translation.x, m.translation.y) == pytest.approx(tuple(pose[k, :2]), abs=1e-6)
        yaw = 2 * math.atan2(m.rotation.z, m.rotation.w)
        assert math.remainder(yaw - pose[k, 2], 2 * math.pi) == pytest.approx(0, abs=1e-6)


def test_the_car_moves_in_the_world_as_the_simulator_drove_it(tmp_path: Path) -> None:
    from multinet.modes import BehavioralMode
    from multinet.sim.drive import drive_expert
    from multinet.sim.world import World

    src = drive_expert(World.generate(0), BehavioralMode.DIRECT, seconds=2.0,
                       out_path=tmp_path / "sim.h5", seed=3)
    with Run(src) as run:
        pose = np.asarray(run.dataset("sim/pose"), np.float64)
        ns = np.round(np.asarray(run.timestamps) * 1e9).astype(np.int64)
    assert np.ptp(pose[:, 0]) > 0.5  # it drove somewhere
    _check_car(_car(_read(_export(src, tmp_path / "sim.mcap"))[1]), pose, ns)


def test_a_run_without_poses_is_placed_by_its_controls(sim_runs, plain) -> None:
    from multinet.trajectory import dead_reckon

    with Run(sim_runs[0]) as run:
        assert run.dataset("sim/pose") is None
        pose = dead_reckon(np.asarray(run.steer), np.asarray(run.motor), run_geometry(run))
        ns = np.round(np.asarray(run.timestamps) * 1e9).astype(np.int64)
    _check_car(_car(plain[1]), pose, ns)


def test_paths_are_in_the_car_frame_at_the_moments_predicted(sim_runs, with_model) -> None:
    paths = [(m, log) for t, _, m, log in with_model[1] if t == "/model/future/path"]
    with Run(sim_runs[0]) as run:
        n = len(run)
        steer, motor = future_controls(np.asarray(run.steer), np.asarray(run.motor))
    assert len(paths) == n // 2  # the odd moments: the even ones have no prediction
    first, _ = paths[0]
    assert first.frame_id == "base_link" and len(first.poses) == 11
    assert (first.poses[0].position.x, first.poses[0].position.y) == (0.0, 0.0)
    assert split_prediction(np.concatenate([steer, motor], axis=1)[1:2])[0].shape == (1, 10)
