"""ROS1 and ROS2 (sqlite3, mcap) bags written by rosbags' writers, imported, compared with spec."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multinet.importers import RosbagOptions, TopicMap, list_topics, plan_rosbag
from multinet.importers.rosbag import resolve_topics
from multinet.modes import BEHAVIORAL_NAMES
from multinet.runs import Run
from multinet.validate import validate

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


def _frames(spec, name: str) -> tuple[int, float, tuple[int, int]]:
    key = {"car_ros1": "ROS1", "car_ros2_sqlite": "ROS2_SQLITE", "car_ros2_mcap": "ROS2_MCAP"}
    k = key[name]
    return getattr(spec, f"{k}_FRAMES"), getattr(spec, f"{k}_HZ"), getattr(spec, f"{k}_SIZE")


@pytest.mark.parametrize("name", ["car_ros1", "car_ros2_sqlite", "car_ros2_mcap"])
def test_bag_imports_with_header_stamps_and_mapped_values(imported, fixture_spec,
                                                          name: str) -> None:
    spec = fixture_spec
    n, hz, _ = _frames(spec, name)
    path = imported[name]
    assert validate(path) == []
    t = np.arange(n) / hz  # header (capture) times; the bag times are later
    with Run(path) as run:
        assert len(run) == n
        np.testing.assert_allclose(run.timestamps - spec.T0, t, atol=1e-6)
        dur = n / hz
        tol = 1e-3 if name == "car_ros2_sqlite" else 1e-5  # servo pulses are whole microseconds
        steer = np.array([(spec.triangle(x, dur) + 1) / 2 for x in t])
        np.testing.assert_allclose(run.steer, steer, atol=tol)
        lo, hi = {"car_ros1": (0.0, 0.6), "car_ros2_sqlite": (0.0, 0.4),
                  "car_ros2_mcap": (-0.2, 0.5)}[name]
        motor = np.array([(spec.ramp(x, dur, lo, hi) + 1) / 2 for x in t])
        np.testing.assert_allclose(run.motor, motor, atol=tol)
        held = [spec.mode_sample_time(x) for x in t]
        assert run.operation.tolist() == [spec.ros_operation(x) for x in held]
        if name != "car_ros2_sqlite":  # that bag has no behavior topic: all default (direct)
            behavioral = [BEHAVIORAL_NAMES.index(spec.ros_behavioral(x)) for x in held]
        else:
            behavioral = [0] * n
        assert run.behavioral.tolist() == behavioral


@pytest.mark.parametrize("name", ["car_ros1", "car_ros2_sqlite", "car_ros2_mcap"])
def test_bag_frames_are_the_right_images(imported, fixture_spec, name: str) -> None:
    spec = fixture_spec
    n, _, (h, w) = _frames(spec, name)
    with Run(imported[name]) as run:
        stereo = name != "car_ros2_sqlite"
        assert bool(run.attrs["stereo"]) is stereo
        for k in (0, n // 2, n - 1):
            for side, camera in (("left", 0), ("right", 1 if stereo else 0)):
                mean = run.frame(k, side).reshape(-1, 3).mean(axis=0)
                # bgr8 (mcap right) must come back as RGB
                np.testing.assert_allclose(mean, spec.colour(k, camera), atol=4)
        assert run.attrs["ingest"]["resize"]["left"]["from"] == [h, w]


def test_bag_time_option_uses_receive_times(tmp_path: Path, fixture_spec) -> None:
    spec = fixture_spec
    plan = plan_rosbag(FIXTURES / "car_ros1.bag", tmp_path / "runs",
                       options=RosbagOptions(time_source="bag"))
    with Run(plan.write(None).path) as run:
        t = np.arange(spec.ROS1_FRAMES) / spec.ROS1_HZ + spec.ROS1_LATENCY_S
        np.testing.assert_allclose(run.timestamps - spec.T0, t, atol=1e-6)


def test_list_topics_counts_and_default_map() -> None:
    topics = {t.name: t for t in list_topics(FIXTURES / "car_ros1.bag")}
    assert topics["/camera/left/image_raw/compressed"].msgtype == "sensor_msgs/msg/CompressedImage"
    assert topics["/camera/right/image_raw"].count == 36
    assert topics["/imu/data"].count == 3
    roles = resolve_topics(list(topics.values()), TopicMap())
    assert roles == {"left": "/camera/left/image_raw/compressed",
                     "right": "/camera/right/image_raw", "steer": "/car/steer",
                     "motor": "/car/motor", "behavioral": "/car/behavioral_mode",
                     "operation": "/car/operation_mode"}
    mono = resolve_topics(list(topics.values()), TopicMap(mono=True))
    assert mono["right"] is None


def test_explicit_map_and_mono(tmp_path: Path, fixture_spec) -> None:
    topics = TopicMap(left="/stereo/right/image_raw", mono=True, operation="/mode/operation")
    plan = plan_rosbag(FIXTURES / "car_ros2_mcap", tmp_path / "runs", name="right only",
                       topics=topics)
    path = plan.write(None).path
    assert path.name == "right_only.h5"
    with Run(path) as run:
        assert not run.attrs["stereo"]
        np.testing.assert_array_equal(run.frame(3, "left"), run.frame(3, "right"))
        np.testing.assert_allclose(run.frame(3).reshape(-1, 3).mean(0),
                                   fixture_spec.colour(3, 1), atol=4)
        assert run.attrs["import"]["topics"]["left"] == "/stereo/right/image_raw"
