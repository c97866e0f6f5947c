"""Damaged tubs and bags: a clear error naming the record or topic, and no run file left behind."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

from multinet.importers import RunExistsError, SourceError, TopicMap, plan_donkeycar, plan_rosbag
from multinet.importers.donkeycar import DonkeyOptions
from multinet.ingest import IngestError
from viewer.cli import main

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


def _no_runs(folder: Path) -> None:
    """Nothing under the runs folder that could pass for a run, partial files included."""
    assert not folder.exists() or list(folder.iterdir()) == []


def _import(tub: Path, runs: Path, **options) -> None:
    for plan in plan_donkeycar(tub, runs, options=DonkeyOptions(**options)):
        plan.write(None)


def _edit_catalog_line(tub: Path, catalog: str, line: int, edit) -> None:
    path = tub / catalog
    lines = path.read_text().splitlines()
    lines[line] = edit(lines[line])
    path.write_text("\n".join(lines) + "\n")


def test_missing_image_names_the_record(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v2")
    (tub / "images" / "12_cam_image_array_.jpg").unlink()
    with pytest.raises(SourceError, match=r"record 12: image 12_cam_image_array_\.jpg is missing"):
        _import(tub, tmp_path / "runs")
    _no_runs(tmp_path / "runs")


def test_broken_json_line_names_the_record(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v2")
    _edit_catalog_line(tub, "catalog_1.catalog", 3, lambda s: s[: len(s) // 2])  # record 23
    with pytest.raises(SourceError, match=r"record 23 \(catalog_1\.catalog line 4\) is not valid"):
        _import(tub, tmp_path / "runs")
    _no_runs(tmp_path / "runs")


def test_broken_deleted_record_is_harmless(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v2")
    _edit_catalog_line(tub, "catalog_0.catalog", 5, lambda s: "{broken")  # record 5: deleted
    _import(tub, tmp_path / "runs")
    assert len(list((tmp_path / "runs").glob("*.h5"))) == 2


def test_unknown_field_type_names_the_field(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v2")
    lines = (tub / "manifest.json").read_text().splitlines()
    types = json.loads(lines[1])
    types[7] = "quaternion"
    lines[1] = json.dumps(types)
    (tub / "manifest.json").write_text("\n".join(lines) + "\n")
    with pytest.raises(SourceError, match=r"field 'behavior/state' has type 'quaternion'"):
        _import(tub, tmp_path / "runs")


def test_unknown_drive_mode_names_the_record(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v2")
    _edit_catalog_line(tub, "catalog_0.catalog", 2, lambda s: s.replace('"user"', '"drunk"'))
    with pytest.raises(SourceError, match=r"record 2: user/mode 'drunk'"):
        _import(tub, tmp_path / "runs")


def test_unknown_behavior_label_needs_a_map(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v2")
    for line in range(8, 16):
        _edit_catalog_line(tub, "catalog_0.catalog", line,
                           lambda s: s.replace('"furtive"', '"Left_Lane"'))
    with pytest.raises(SourceError, match=r"record 8: 'Left_Lane' is not a behavioral mode.*"
                                          r"--behavior-map Left_Lane=direct"):
        _import(tub, tmp_path / "runs")
    _import(tub, tmp_path / "runs", behavior_map={"Left_Lane": "furtive"})


def test_undecodable_image_names_the_record_and_leaves_no_file(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v1")
    image = tub / "9_cam-image_array_.jpg"
    image.write_bytes(image.read_bytes()[:200])  # cut short: found only when frames are read
    with pytest.raises(IngestError, match=r"record 9: image 9_cam-image_array_\.jpg cannot be"):
        _import(tub, tmp_path / "runs")
    _no_runs(tmp_path / "runs")


def test_v1_broken_record_file_names_it(tub_copy, tmp_path: Path) -> None:
    tub = tub_copy("tub_v1")
    (tub / "record_7.json").write_text('{"user/angle": 0.1, ')
    with pytest.raises(SourceError, match=r"record_7\.json: record 7 is not valid JSON"):
        _import(tub, tmp_path / "runs")


def test_existing_run_is_never_overwritten(tmp_path: Path, capsys) -> None:
    args = ["import", "donkeycar", str(FIXTURES / "tub_v1"), "--out", str(tmp_path)]
    assert main(args) == 0
    before = (tmp_path / "runs" / "tub_v1.h5").read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists; runs are never overwritten" in err[0]
    assert (tmp_path / "runs" / "tub_v1.h5").read_bytes() == before
    with pytest.raises(RunExistsError):
        plan_donkeycar(FIXTURES / "tub_v1", tmp_path / "runs")


def _bag_without_steer(path: Path) -> Path:
    """A real ROS2 bag (rosbags' writer) with a camera and a motor, but no steering topic."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=9) as w:
        img = w.add_connection("/cam/image_raw", "sensor_msgs/msg/Image", typestore=store)
        motor = w.add_connection("/motor", "std_msgs/msg/Float32", typestore=store)
        Header = store.types["std_msgs/msg/Header"]
        Time = store.types["builtin_interfaces/msg/Time"]
        for k in range(5):
            msg = store.types["sensor_msgs/msg/Image"](
                header=Header(stamp=Time(sec=100, nanosec=k * 10**8), frame_id="cam"),
                height=2, width=2, encoding="rgb8", is_bigendian=0, step=6,
                data=np.zeros(12, np.uint8))
            w.write(img, 100 * 10**9 + k * 10**8, store.serialize_cdr(msg, msg.__msgtype__))
            m = store.types["std_msgs/msg/Float32"](data=0.0)
            w.write(motor, 100 * 10**9 + k * 10**8, store.serialize_cdr(m, m.__msgtype__))
    return path


def test_bag_missing_topic_is_named(tmp_path: Path, capsys) -> None:
    bag = _bag_without_steer(tmp_path / "no_steer")
    with pytest.raises(SourceError, match=r"no steer topic found.*--steer TOPIC"):
        plan_rosbag(bag, tmp_path / "runs")
    with pytest.raises(SourceError, match=r"topic '/car/steering' \(--steer\) is not in the bag"):
        plan_rosbag(bag, tmp_path / "runs", topics=TopicMap(steer="/car/steering"))
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    _no_runs(tmp_path / "runs")


def test_bag_mistyped_topic_is_named(tmp_path: Path) -> None:
    bag = FIXTURES / "car_ros1.bag"
    with pytest.raises(SourceError, match=r"'/camera/right/image_raw' \(--steer\) is "
                                          r"sensor_msgs/msg/Image; steer needs"):
        plan_rosbag(bag, tmp_path / "runs", topics=TopicMap(steer="/camera/right/image_raw"))
    with pytest.raises(SourceError, match=r"topic /car/behavioral_mode message 0: 'direct' is "
                                          r"not a number"):
        plan_rosbag(bag, tmp_path / "runs", topics=TopicMap(steer="/car/behavioral_mode"))
    with pytest.raises(SourceError, match=r"'/car/steer' \(--operation\) is "
                                          r"std_msgs/msg/Float32"):
        plan_rosbag(bag, tmp_path / "runs", topics=TopicMap(operation="/car/steer"))
    _no_runs(tmp_path / "runs")


def test_not_a_bag(tmp_path: Path) -> None:
    fake = tmp_path / "fake.bag"
    fake.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 64)
    with pytest.raises(SourceError, match=r"fake\.bag: not a readable ROS bag"):
        plan_rosbag(fake, tmp_path / "runs")
