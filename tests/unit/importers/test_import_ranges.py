"""Ranges decided from the data and the metadata (issue 26): an assumed range the values leave is
refused with one line naming the signal, its observed min/max and the flag; `--list` shows each
signal's range; negative ranges parse in every spelling; `--episodes`; a 1-frame episode is
skipped with one line. Every dataset and bag here was written by the peers' own libraries."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from multinet.importers.common import ChosenRange, LinearMap, SourceError, parse_index_list
from multinet.importers.lerobot import LeRobotOptions, plan_lerobot
from multinet.runs import Run
from tests.fixtures.make_fixtures import lerobot_spec as spec
from viewer.cli import joined_values, main

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"


def _copy(tmp_path: Path, name: str) -> Path:
    dst = tmp_path / "src" / name
    shutil.copytree(FIXTURES / name, dst)
    return dst


def _one_line(capsys, argv: list[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = [ln for ln in capsys.readouterr().err.strip().splitlines()
           if ln.strip() and "frame/s]" not in ln]
    assert len(err) == 1, err
    return err[0]


def _scale_action(ds: Path, factor: float) -> None:
    """The fixture's action column times `factor`: a dataset recorded in other units."""
    table = pq.read_table(ds / DATA)
    schema = table.schema
    k = table.schema.get_field_index("action")
    values = np.asarray(table["action"].to_pylist(), np.float32) * factor
    col = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel(), pa.float32()), 2)
    table = table.set_column(k, schema.field(k), col.cast(schema.field(k).type))
    pq.write_table(table.replace_schema_metadata(schema.metadata), ds / DATA)


def test_lerobot_values_outside_the_assumed_range_are_refused(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _scale_action(ds, 1000.0)  # servo-like units
    line = _one_line(capsys, ["import", "lerobot", str(ds), "--out", str(tmp_path / "ws")])
    lo = min(spec.angle(e, i) for e, n in enumerate(spec.V30_EPISODES) for i in range(n))
    assert "steer action:angle" in line and "--steer-range" in line, line
    assert f"{np.float32(lo * 1000):g}.." in line, line  # the observed minimum
    assert not (tmp_path / "ws" / "runs").exists() or not list((tmp_path / "ws/runs").iterdir())
    # the flag it names imports it, with the values mapped from that range
    assert main(["import", "lerobot", str(ds), "--out", str(tmp_path / "ws"),
                 "--steer-range", "-1000,1000", "--motor-range", "-1000,1000"]) == 0
    with Run(tmp_path / "ws/runs/lerobot_v30_video_episode0.h5") as run:
        want = (np.float32([spec.angle(0, i) for i in range(len(run))]) + 1) / 2
        np.testing.assert_allclose(run.steer, want, atol=1e-6)


def test_list_prints_each_signal_with_its_range_and_values(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _scale_action(ds, 1000.0)
    capsys.readouterr()
    assert main(["import", "lerobot", "--list", str(ds)]) == 0
    out = capsys.readouterr().out
    assert "steer: action:angle read as -1,1 (assumed" in out, out
    assert "the import stops; pass --steer-range" in out, out
    assert main(["import", "rosbag", "--list", str(FIXTURES / "car_ros2_sqlite")]) == 0
    out = capsys.readouterr().out
    assert "values 1100..1900: outside it, the import stops; pass --steer-range" in out, out


def test_pwm_bag_with_default_flags_is_refused_naming_the_flag(tmp_path: Path, capsys) -> None:
    line = _one_line(capsys, ["import", "rosbag", str(FIXTURES / "car_ros2_sqlite"),
                              "--out", str(tmp_path / "ws")])
    assert "/vehicle/steering_pwm (steer): values span 1100..1900" in line, line
    assert "--steer-range" in line, line


@pytest.mark.parametrize("spelling", [["--steer-range", "-1,1"], ["--steer-range=-1,1"],
                                      ["--steer-range", "-1.0,1.0"], ["--steer-range", "1,-1"]])
def test_negative_ranges_parse_in_every_spelling(spelling: list[str], tmp_path: Path,
                                                 capsys) -> None:
    for source in ("rosbag", "lerobot"):
        path = FIXTURES / ("car_ros2.mcap" if source == "rosbag" else "lerobot_v21")
        ws = tmp_path / source
        assert main(["import", source, str(path), "--out", str(ws), *spelling,
                     "--motor-range", "-1,1"]) == 0, capsys.readouterr().err
        assert list((ws / "runs").glob("*.h5"))


def test_joined_values_only_joins_a_range_after_an_option() -> None:
    assert joined_values(["--steer-range", "-1,1", "x"]) == ["--steer-range=-1,1", "x"]
    assert joined_values(["--gap-factor", "-2"]) == ["--gap-factor", "-2"]  # argparse's own
    assert joined_values(["--a=1", "-1,1"]) == ["--a=1", "-1,1"]


def test_episodes_list(tmp_path: Path) -> None:
    assert parse_index_list("0,2-5") == {0, 2, 3, 4, 5}
    for bad in ("a", "3-1", "-1", "1,,2"):
        with pytest.raises(ValueError):
            parse_index_list(bad)
    plans = plan_lerobot(FIXTURES / "lerobot_v30_video", tmp_path / "runs",
                         options=LeRobotOptions(episodes=frozenset({1})))
    assert [p.path.name for p in plans] == ["lerobot_v30_video_episode1.h5"]
    with pytest.raises(SourceError, match="--episodes 7: no such episode .episodes 0-1"):
        plan_lerobot(FIXTURES / "lerobot_v30_video", tmp_path / "runs",
                     options=LeRobotOptions(episodes=frozenset({0, 7})))


def _one_frame_episode(ds: Path) -> None:
    """Episode 1 of the fixture cut to its first frame, rows and episode table alike."""
    data = pq.read_table(ds / DATA)
    ep = np.asarray(data["episode_index"].to_pylist())
    frame = np.asarray(data["frame_index"].to_pylist())
    keep = (ep == 0) | (frame == 0)
    pq.write_table(data.filter(pa.array(keep)), ds / DATA)
    episodes = pq.read_table(ds / EPISODES).to_pylist()
    start = episodes[1]["dataset_from_index"]
    episodes[1].update(length=1, dataset_to_index=start + 1)
    for key in [k for k in episodes[1] if k.endswith("/to_timestamp")]:
        episodes[1][key] = episodes[1][key.replace("to_", "from_")] + 1 / spec.FPS
    table = pa.Table.from_pylist(episodes, schema=pq.read_schema(ds / EPISODES))
    pq.write_table(table, ds / EPISODES)
    info = json.loads((ds / "meta/info.json").read_text())
    info["total_frames"] = int(keep.sum())
    (ds / "meta/info.json").write_text(json.dumps(info))


def test_a_one_frame_episode_is_skipped_with_one_line(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _one_frame_episode(ds)
    capsys.readouterr()
    assert main(["import", "lerobot", str(ds), "--out", str(tmp_path / "ws")]) == 0
    out = capsys.readouterr().out
    assert "episode 1 skipped: 1 frame(s); a run needs at least 2" in out, out
    assert [p.name for p in (tmp_path / "ws/runs").glob("*.h5")] == \
        ["lerobot_v30_video_episode0.h5"]
    line = _one_line(capsys, ["import", "lerobot", str(ds), "--episodes", "1",
                              "--out", str(tmp_path / "ws2")])
    assert "no episode to import (episode 1 skipped: 1 frame(s)" in line, line


def test_refuse_outside_trusts_given_ranges_and_float32_ends() -> None:
    from multinet.importers.common import refuse_outside

    assumed = ChosenRange(LinearMap(), "assumed", assumed=True)
    refuse_outside(np.float32([-1.0, 1.0]), assumed, "x", "--x")  # the ends are inside
    with pytest.raises(SourceError, match=r"x: values span -1\.5\.\.1, .*--x LO,HI"):
        refuse_outside(np.array([-1.5, 1.0]), assumed, "x", "--x")
    refuse_outside(np.array([-1.5]), ChosenRange(LinearMap(), "--x", assumed=False), "x", "--x")


# --- the smaller points of issue 26 --------------------------------------------------------------

def test_the_suggested_task_map_is_shell_quoted(tmp_path: Path) -> None:
    ds = _copy(tmp_path, "lerobot_v21")
    (ds / "meta/tasks.jsonl").write_text("".join(
        json.dumps({"task_index": i, "task": t}) + "\n"
        for i, t in enumerate(["Keep left", "Follow the car", "Sneak"])))
    with pytest.raises(SourceError, match="map it with --behavioral-map 'Keep left=direct'$"):
        plan_lerobot(ds, tmp_path / "c", options=LeRobotOptions(mode_from="task"))


def test_the_report_says_which_topic_became_the_operation_mode(tmp_path: Path, capsys) -> None:
    capsys.readouterr()
    assert main(["import", "rosbag", str(FIXTURES / "car_ros2.mcap"),
                 "--out", str(tmp_path / "ws")]) == 0
    out = capsys.readouterr().out
    assert "operation: /mode is the operation mode (found by content" in out, out
    assert "behavioral: /car/state is the behavioral mode (found by content" in out, out
    assert "steer: /steering read as -1,1 (assumed" in out, out


def test_our_mcap_of_a_sim_run_reimports_without_stamp_notes(tmp_path: Path, capsys) -> None:
    """A simulated drive's clock starts at 0: frame 0 stamped t = 0 is a stamp, not unset."""
    from multinet.sim.drive import drive_expert
    from multinet.sim.world import World

    run = drive_expert(World.generate(0), 0, seconds=0.5, out_path=tmp_path / "sim.h5", seed=1)
    with Run(run) as r:
        assert r.timestamps[0] == 0.0
    assert main(["export", "mcap", str(run), "--out", str(tmp_path / "sim.mcap")]) == 0
    capsys.readouterr()
    assert main(["import", "rosbag", str(tmp_path / "sim.mcap"), "--out",
                 str(tmp_path / "ws")]) == 0
    out = capsys.readouterr().out
    assert "header stamps are zero" not in out, out
    with Run(run) as a, Run(tmp_path / "ws/runs/sim.h5") as b:
        assert len(a) == len(b)
        np.testing.assert_allclose(b.timestamps, a.timestamps, atol=1e-9)
