"""`multinet-view import donkeycar|rosbag`: exit codes, one-line errors, runs in WORKSPACE/runs."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from viewer.cli import main

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"


def test_import_both_tubs_then_validate(tmp_path: Path, capsys) -> None:
    tubs = [str(FIXTURES / "tub_v2"), str(FIXTURES / "tub_v1")]
    assert main(["import", "donkeycar", *tubs, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    names = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert names == ["tub_v1.h5", "tub_v2_session0.h5", "tub_v2_session1.h5"]
    assert "22 frames" in out and "gap" in out
    assert main(["validate", str(tmp_path / "runs")]) == 0


def test_rosbag_list_prints_topics_types_counts_and_map(capsys) -> None:
    assert main(["import", "rosbag", "--list", str(FIXTURES / "car_ros2_sqlite")]) == 0
    out = capsys.readouterr().out
    assert "/vehicle/steering_pwm" in out and "std_msgs/msg/Int32" in out and " 86" in out
    assert "steer=/vehicle/steering_pwm" in out and "right=-" in out


def test_rosbag_import_with_ranges_and_name(tmp_path: Path, capsys) -> None:
    args = ["import", "rosbag", str(FIXTURES / "car_ros2_sqlite"), "--out", str(tmp_path),
            "--steer-range", "1000,2000", "--motor-range", "1000,2000", "--name", "pwm car"]
    assert main(args) == 0
    assert (tmp_path / "runs" / "pwm_car.h5").is_file()
    assert main(["info", str(tmp_path / "runs" / "pwm_car.h5")]) == 0


def test_one_line_errors(tmp_path: Path, capsys) -> None:
    cases = [
        ["import", "rosbag", str(FIXTURES / "car_ros1.bag")],  # no --out
        ["import", "rosbag", str(FIXTURES / "car_ros1.bag"), "--out", str(tmp_path),
         "--steer-range", "0,0"],
        ["import", "rosbag", str(FIXTURES / "car_ros1.bag"), "--out", str(tmp_path),
         "--operation-map", "3=sleepy"],
        ["import", "donkeycar", str(tmp_path / "nope"), "--out", str(tmp_path)],
        ["import", "donkeycar", str(FIXTURES / "tub_v1"), str(FIXTURES / "tub_v2"),
         "--name", "x", "--out", str(tmp_path)],
        ["import", "donkeycar", str(FIXTURES / "car_ros2_mcap"), "--out", str(tmp_path)],
    ]
    for args in cases:
        capsys.readouterr()
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("multinet-view import: "), (args, err)
    assert not (tmp_path / "runs").exists()


def test_same_name_twice_in_one_batch_is_refused(tmp_path: Path, capsys) -> None:
    a, b = tmp_path / "a" / "tub", tmp_path / "b" / "tub"
    for d in (a, b):
        shutil.copytree(FIXTURES / "tub_v1", d)
    assert main(["import", "donkeycar", str(a), str(b), "--out", str(tmp_path / "ws")]) == 2
    assert "would both be tub.h5" in capsys.readouterr().err
    assert not (tmp_path / "ws" / "runs").exists()


def test_console_script_shows_progress(tmp_path: Path) -> None:
    """The real entry point: the progress bar goes to stderr, the report to stdout."""
    proc = subprocess.run(
        [sys.executable, "-m", "viewer.cli", "import", "rosbag", str(FIXTURES / "car_ros1.bag"),
         "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "car_ros1.h5: 36 frames" in proc.stdout
    assert "frame" in proc.stderr  # tqdm's bar
