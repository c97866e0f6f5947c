"""Bare .mcap files (ros1 and ros2 profiles) written by the `mcap` writers, imported like bags.

The fixtures (tests/fixtures/car_ros{1,2}.mcap, made by make_fixtures/make_mcap.py) also carry
mode topics under names the old name rules missed (`/mode`, `/car/state`) and signals that
start 0.5 ms after the first frame: every frame must come through.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from multinet.importers import SourceError, plan_rosbag
from multinet.importers.rosbag import suggest_topics
from multinet.modes import BEHAVIORAL_NAMES
from multinet.runs import Run
from multinet.validate import validate

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
OPERATION = {"manual": 0, "auto": 1, "override": 2}


def _held(spec, t: np.ndarray) -> list[float]:
    return [spec.mode_sample_time(x) for x in t]


def _signal(spec, n: int, hz: float, value) -> np.ndarray:  # noqa: ANN001 - a spec function
    """What the run must hold: the spec's samples, on [0, 1], linear between them, held at the
    edges (the first sample comes 0.5 ms after the first frame)."""
    st = np.array(spec.mcap_signal_times(n, hz))
    return np.interp(np.arange(n) / hz, st, [(value(x) + 1) / 2 for x in st])


def test_ros2_profile_mcap_imports_every_frame_and_finds_modes_by_content(
        tmp_path: Path, fixture_spec) -> None:
    spec = fixture_spec
    n, hz = spec.MCAP_ROS2_FRAMES, spec.MCAP_ROS2_HZ
    report = plan_rosbag(FIXTURES / "car_ros2.mcap", tmp_path / "runs").write(None)
    assert report.dropped == 0 and report.frames == n  # the edge frames are kept
    assert validate(report.path) == []
    t = np.arange(n) / hz
    dur = n / hz
    with Run(report.path) as run:
        np.testing.assert_allclose(run.timestamps - spec.T0, t, atol=1e-6)
        steer = _signal(spec, n, hz, lambda x: spec.triangle(x, dur))
        np.testing.assert_allclose(run.steer, steer, atol=1e-6)  # Float32 rounding
        motor = _signal(spec, n, hz, lambda x: spec.ramp(x, dur, 0.0, 0.5))
        np.testing.assert_allclose(run.motor, motor, atol=1e-6)
        held = _held(spec, t)
        assert run.operation.tolist() == [OPERATION[spec.mcap_operation(x)] for x in held]
        assert run.behavioral.tolist() == [BEHAVIORAL_NAMES.index(spec.mcap_behavioral(x))
                                           for x in held]
        for k in (0, n // 2, n - 1):
            for side, camera in (("left", 0), ("right", 1)):
                mean = run.frame(k, side).reshape(-1, 3).mean(axis=0)
                np.testing.assert_allclose(mean, spec.colour(k, camera), atol=4)
        assert run.attrs["import"]["topics"]["operation"] == "/mode"
        assert run.attrs["import"]["ros_version"] == 2


def test_ros1_profile_mcap_imports_through_the_mcap_reader(tmp_path: Path, fixture_spec) -> None:
    spec = fixture_spec
    n, hz = spec.MCAP_ROS1_FRAMES, spec.MCAP_ROS1_HZ
    report = plan_rosbag(FIXTURES / "car_ros1.mcap", tmp_path / "runs").write(None)
    assert (report.frames, report.dropped) == (n, 0)
    t = np.arange(n) / hz
    with Run(report.path) as run:
        assert run.attrs["import"]["ros_version"] == 1 and bool(run.attrs["stereo"]) is False
        np.testing.assert_allclose(run.timestamps - spec.T0, t, atol=1e-6)
        steer = _signal(spec, n, hz, lambda x: spec.triangle(x, n / hz))
        np.testing.assert_allclose(run.steer, steer, atol=1e-6)
        assert run.operation.tolist() == [OPERATION[spec.mcap_operation(x)]
                                          for x in _held(spec, t)]
        assert run.behavioral.tolist() == [0] * n  # no behavioral topic: the default
        for k in (0, n - 1):
            mean = run.frame(k, "left").reshape(-1, 3).mean(axis=0)
            np.testing.assert_allclose(mean, spec.colour(k, 0), atol=4)  # raw rgb8: lossless


def test_suggested_map_says_how_each_mode_topic_was_found() -> None:
    _, roles, why = suggest_topics(FIXTURES / "car_ros2.mcap")
    assert roles["operation"] == "/mode" and roles["behavioral"] == "/car/state"
    assert why["behavioral"].startswith("by content") and "furtive" in why["behavioral"]
    _, roles, why = suggest_topics(FIXTURES / "car_ros1.mcap")
    assert roles["operation"] == "/vehicle/drive_mode_status"
    assert why["operation"].startswith("by name")
    assert roles["behavioral"] is None and roles["right"] is None


def test_list_prints_the_mode_mapping_it_will_use() -> None:
    out = subprocess.run([sys.executable, "-m", "viewer.cli", "import", "rosbag",
                          str(FIXTURES / "car_ros2.mcap"), "--list"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "behavioral=/car/state, operation=/mode" in out.stdout
    assert "operation: /mode found by content (auto, manual, override)" in out.stdout


@pytest.mark.parametrize("content, problem", [
    (b"not an mcap at all", "not an MCAP file"),
    (None, "not a readable MCAP file"),  # the magic, then a cut
])
def test_bad_mcap_is_one_line_naming_the_file(tmp_path: Path, content: bytes | None,
                                             problem: str) -> None:
    bad = tmp_path / "broken.mcap"
    data = (FIXTURES / "car_ros2.mcap").read_bytes()
    bad.write_bytes(content if content is not None else data[:40])
    with pytest.raises(SourceError, match=problem) as e:
        plan_rosbag(bad, tmp_path / "runs")
    assert str(bad) in str(e.value)
    out = subprocess.run([sys.executable, "-m", "viewer.cli", "import", "rosbag", str(bad),
                          "--out", str(tmp_path / "ws")], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and problem in lines[0]


@pytest.mark.parametrize("fixture", ["car_ros1.mcap", "car_ros2.mcap"])
def test_damaged_chunk_is_one_line_naming_the_file(tmp_path: Path, fixture: str) -> None:
    data = bytearray((FIXTURES / fixture).read_bytes())
    for i in range(1000, 1400):  # inside the first chunk; the summary stays readable
        data[i] ^= 0x5A
    bad = tmp_path / fixture
    bad.write_bytes(bytes(data))
    for extra in (["--out", str(tmp_path / "ws")], ["--list"]):
        out = subprocess.run([sys.executable, "-m", "viewer.cli", "import", "rosbag", str(bad),
                              *extra], capture_output=True, text=True, timeout=120)
        text = (out.stderr + out.stdout).strip().splitlines()
        assert "Traceback" not in out.stderr
        assert any(str(bad) in line and "damaged" in line for line in text), text
        if "--out" in extra:
            assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "ws" / "runs").exists() or not list((tmp_path / "ws" / "runs").iterdir())


def test_mcap_of_another_profile_is_refused(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "json.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        schema = w.register_schema("foxglove.Log", "jsonschema", b"{}")
        channel = w.register_channel("/log", "json", schema)
        w.add_message(channel, log_time=1, publish_time=1, data=b"{}")
        w.finish()
    with pytest.raises(SourceError, match="profile '' is not ros1 or ros2"):
        plan_rosbag(path, tmp_path / "runs")
