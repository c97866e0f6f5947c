"""`export lerobot`: runs -> a LeRobot v3.0 dataset that imports back as the same runs, laid out
field by field as lerobot 0.4.4's own LeRobotDataset lays out tests/fixtures/lerobot_v30_video."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from multinet.exporters.lerobot import ExportError, export_lerobot
from multinet.importers.lerobot import FeatureMap, plan_lerobot
from multinet.modes import OperationMode
from multinet.runs import Run, RunWriter
from multinet.video_files import Mp4
from tests.unit.exporters.conftest import OPERATION_0
from viewer.cli import main

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
LEROBOT = FIXTURES / "lerobot_v30_video"  # written by lerobot 0.4.4
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
# Measured on the simulator's 94x168 frames (AV1 crf 18, yuv420p, then the run's JPEG q90 on
# import): per-frame mean absolute error 3.0-3.1 levels, the worst frame 3.7-3.9
# (benchmarks/lerobot_video_loss.py).
VIDEO_MEAN = 5.0
OURS_ONLY = "operation_mode"  # the one feature lerobot's fixture has no counterpart of
CONTROLS = ("action", "observation.state")


@pytest.fixture(scope="module")
def exported(sim_runs, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "dataset"
    report = export_lerobot(sim_runs, out)
    assert (report.episodes, report.frames) == (2, 45 + 30)
    return out


@pytest.fixture(scope="module")
def reimported(exported, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    runs = tmp_path_factory.mktemp("again") / "runs"
    return [p.write(None).path for p in plan_lerobot(exported, runs)]


def test_reimport_gives_the_same_runs(sim_runs, effective, reimported) -> None:
    assert len(reimported) == len(sim_runs)
    for src, back, behavioral in zip(sim_runs, reimported, effective, strict=True):
        with Run(src) as a, Run(back) as b:
            assert len(a) == len(b)
            np.testing.assert_array_equal(a.steer, b.steer)  # float32 both ways, unit range
            np.testing.assert_array_equal(a.motor, b.motor)
            np.testing.assert_array_equal(b.behavioral, behavioral)  # the label edit included
            np.testing.assert_array_equal(a.operation, b.operation)
            np.testing.assert_allclose(b.timestamps, np.arange(len(a)) / 30.0, atol=1e-6)
            for camera in ("left", "right"):
                for k in range(len(a)):
                    err = np.abs(a.frame(k, camera).astype(int) - b.frame(k, camera)).mean()
                    assert err < VIDEO_MEAN, (src.name, camera, k, err)


def test_left_and_right_stay_apart(sim_runs, reimported) -> None:
    with Run(sim_runs[0]) as a, Run(reimported[0]) as b:
        same = np.abs(b.frame(5, "left").astype(int) - a.frame(5, "left")).mean()
        other = np.abs(b.frame(5, "left").astype(int) - a.frame(5, "right")).mean()
        assert same < other


def test_intervention_alone_marks_the_corrections(exported, tmp_path: Path) -> None:
    """A reader that knows only LeRobot's HG-DAgger flag sees the corrections."""
    table = pq.read_table(exported / DATA)
    ep0 = np.asarray(table["episode_index"]) == 0
    assert np.asarray(table["intervention"])[ep0].tolist() == \
        [op == OperationMode.CORRECTIONAL for op in OPERATION_0]
    plan = plan_lerobot(exported, tmp_path, features=FeatureMap(intervention="intervention"))[0]
    with Run(plan.write(None).path) as run:
        want = [OperationMode.CORRECTIONAL if op == OperationMode.CORRECTIONAL
                else OperationMode.AUTONOMOUS for op in OPERATION_0]
        assert run.operation.tolist() == [int(w) for w in want]


def test_tasks_are_the_behavioral_modes(exported, effective) -> None:
    tasks = pq.read_table(exported / "meta/tasks.parquet").to_pylist()
    names = {r["task_index"]: r["__index_level_0__"] for r in tasks}
    assert sorted(names.values()) == ["direct", "follow", "furtive"]
    rows = pq.read_table(exported / DATA)
    got = [names[i] for i in rows["task_index"].to_pylist()]
    want = [("direct", "follow", "furtive")[b] for e in effective for b in e]
    assert got == want
    episodes = pq.read_table(exported / EPISODES).to_pylist()
    assert episodes[0]["tasks"] == ["direct", "furtive", "follow"]
    assert episodes[1]["tasks"] == ["follow"]


# --- the layout, field by field against lerobot's own ------------------------------------------

def _json(ds: Path, name: str) -> dict:
    return json.loads((ds / name).read_text())


def test_info_matches_lerobots(exported) -> None:
    ours, theirs = _json(exported, "meta/info.json"), _json(LEROBOT, "meta/info.json")
    assert set(ours) == set(theirs)
    for key in ("codebase_version", "chunks_size", "data_files_size_in_mb",
                "video_files_size_in_mb", "data_path", "video_path"):
        assert ours[key] == theirs[key], key
    assert ours["splits"] == {"train": "0:2"} and ours["total_frames"] == 75
    assert set(ours["features"]) - set(theirs["features"]) == {OURS_ONLY}
    for name, spec in theirs["features"].items():
        mine = ours["features"][name]
        # the one key added: the controls state their units (lerobot reads dtype/shape/names)
        assert set(mine) - set(spec) == ({"info"} if name in CONTROLS else set()), name
        assert set(spec) <= set(mine), name
        assert mine["dtype"] == spec["dtype"] and len(mine["shape"]) == len(spec["shape"]), name
        if "info" in spec and name not in CONTROLS:
            assert set(mine["info"]) == set(spec["info"]), name
            assert {k: v for k, v in mine["info"].items() if k not in
                    ("video.height", "video.width", "video.fps")} == \
                {k: v for k, v in spec["info"].items() if k not in
                 ("video.height", "video.width", "video.fps")}
    assert ours["features"]["action"]["names"] == ["steer", "motor"]
    assert ours["features"]["observation.images.left"]["shape"] == [94, 168, 3]


def test_controls_are_in_the_exports_one_convention(sim_runs, exported) -> None:
    """[-1, 1] as MCAP and the tub write them, stated in info.json, read back as stated."""
    info = _json(exported, "meta/info.json")
    for name in CONTROLS:
        assert info["features"][name]["info"]["range"] == {"steer": [-1.0, 1.0],
                                                           "motor": [-1.0, 1.0]}
        assert "full left" in info["features"][name]["info"]["units"]["steer"]
    action = np.asarray(pq.read_table(exported / DATA)["action"].to_pylist())
    with Run(sim_runs[0]) as run:
        n = len(run)
        np.testing.assert_allclose(action[:n, 0], 2 * np.asarray(run.steer, np.float64) - 1,
                                   atol=1e-7)
        np.testing.assert_allclose(action[:n, 1], 2 * np.asarray(run.motor, np.float64) - 1,
                                   atol=1e-7)
    plan = plan_lerobot(exported, exported.parent / "list")[0]
    assert any("read as -1,1 (meta/info.json" in note for note in plan.notes)


def test_a_stated_range_is_taken_as_given(exported, tmp_path: Path) -> None:
    """A dataset that says its steer spans [0, 2] is read from [0, 2], not assumed -1,1."""
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(exported, ds)
    info = _json(ds, "meta/info.json")
    info["features"]["action"]["info"]["range"]["steer"] = [-3.0, 1.0]
    (ds / "meta/info.json").write_text(json.dumps(info))
    runs = [p.write(None).path for p in plan_lerobot(ds, tmp_path / "runs")]
    action = np.asarray(pq.read_table(ds / DATA)["action"].to_pylist())
    with Run(runs[0]) as run:
        np.testing.assert_allclose(run.steer, (action[:len(run), 0] + 3) / 4, atol=1e-7)


def test_data_file_matches_lerobots(exported) -> None:
    ours, theirs = pq.read_schema(exported / DATA), pq.read_schema(LEROBOT / DATA)
    assert set(ours.names) - set(theirs.names) == {OURS_ONLY}
    for name in theirs.names:
        assert ours.field(name).type == theirs.field(name).type, name
    hf_ours = json.loads(ours.metadata[b"huggingface"])["info"]["features"]
    hf_theirs = json.loads(theirs.metadata[b"huggingface"])["info"]["features"]
    assert {k: v for k, v in hf_ours.items() if k != OURS_ONLY} == hf_theirs


def test_episode_table_matches_lerobots(exported) -> None:
    ours, theirs = pq.read_schema(exported / EPISODES), pq.read_schema(LEROBOT / EPISODES)
    assert {n for n in ours.names if f"/{OURS_ONLY}/" not in n} == set(theirs.names)
    for name in theirs.names:
        assert ours.field(name).type == theirs.field(name).type, name
    rows = pq.read_table(exported / EPISODES).to_pylist()
    assert [(r["dataset_from_index"], r["dataset_to_index"], r["length"]) for r in rows] == \
        [(0, 45, 45), (45, 75, 30)]
    assert rows[1]["videos/observation.images.right/from_timestamp"] == pytest.approx(1.5)
    assert rows[1]["videos/observation.images.right/to_timestamp"] == pytest.approx(2.5)


def test_tasks_and_stats_match_lerobots(exported) -> None:
    ours, theirs = (pq.read_schema(d / "meta/tasks.parquet") for d in (exported, LEROBOT))
    assert ours.names == theirs.names and ours.types == theirs.types
    assert json.loads(ours.metadata[b"pandas"])["index_columns"] == \
        json.loads(theirs.metadata[b"pandas"])["index_columns"]
    s_ours, s_theirs = _json(exported, "meta/stats.json"), _json(LEROBOT, "meta/stats.json")
    assert set(s_ours) - set(s_theirs) == {OURS_ONLY}
    for name, stats in s_theirs.items():
        assert set(s_ours[name]) == set(stats), name
        for key, value in stats.items():
            assert np.shape(s_ours[name][key]) == np.shape(value), (name, key)
    assert s_ours["observation.images.left"]["count"] == [75]


def test_videos_match_lerobots(exported) -> None:
    for ds in (exported, LEROBOT):
        with Mp4(ds / "videos/observation.images.left/chunk-000/file-000.mp4") as c:
            s = c.streams.video[0]
            frames = sum(1 for _ in c.decode(s))
            assert s.codec_context.name in ("libdav1d", "av1", "libaom-av1")
            assert s.codec_context.pix_fmt == "yuv420p"
            assert frames == (75 if ds == exported else 36)


# --- refusals ------------------------------------------------------------------------------------

def test_never_writes_over_a_folder(sim_runs, tmp_path: Path) -> None:
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(ExportError, match="not an empty folder"):
        export_lerobot(sim_runs, out)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert export_lerobot(sim_runs[1:], empty).episodes == 1


def test_runs_of_different_rates_are_refused(sim_runs, tmp_path: Path) -> None:
    other = tmp_path / "slow.h5"
    with Run(sim_runs[1]) as run, RunWriter(other, frame_rate=20.0) as w:
        for k in range(3):
            w.append(run.frame(k), run.frame(k, "right"), timestamp=k / 20, steer=0.5,
                     motor=0.5, behavioral=0, operation=0)
    with pytest.raises(ExportError, match="one frame rate"):
        export_lerobot([sim_runs[1], other], tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_cli(sim_runs, tmp_path: Path, capsys) -> None:
    ws = sim_runs[0].parent.parent
    out = tmp_path / "ds"
    assert main(["export", "lerobot", "mixed", "plain", "--workspace", str(ws),
                 "--out", str(out)]) == 0
    assert "2 episode(s), 75 frames, av1 video" in capsys.readouterr().out
    for args in (["export", "lerobot", "nope", "--workspace", str(ws), "--out", str(out)],
                 ["export", "lerobot", "mixed", "--workspace", str(ws), "--out", str(out)],
                 ["export", "lerobot", "mixed", "mixed", "--workspace", str(ws),
                  "--out", str(tmp_path / "x")]):
        assert main(args) == 2, args
        err = [ln for ln in capsys.readouterr().err.splitlines()
               if ln.startswith("multinet-view")]
        assert len(err) == 1 and err[0].startswith("multinet-view export: "), err


def test_codec_h264_plays_everywhere_and_imports_back(sim_runs, tmp_path: Path,
                                                      capsys) -> None:
    """`--codec h264`: the videos are H.264 (what every browser plays), info.json says so, and
    the frames come back within the same bound as AV1's."""
    out = tmp_path / "h264"
    assert main(["export", "lerobot", str(sim_runs[1]), "--out", str(out), "--codec",
                 "h264"]) == 0
    info = _json(out, "meta/info.json")
    assert {info["features"][k]["info"]["video.codec"] for k in
            ("observation.images.left", "observation.images.right")} == {"h264"}
    with Mp4(out / "videos/observation.images.left/chunk-000/file-000.mp4") as c:
        assert c.streams.video[0].codec_context.name == "h264"
    back = plan_lerobot(out, tmp_path / "runs")[0].write(None).path
    with Run(sim_runs[1]) as a, Run(back) as b:
        for k in range(len(a)):
            err = np.abs(a.frame(k, "left").astype(int) - b.frame(k, "left")).mean()
            assert err < VIDEO_MEAN, (k, err)
    capsys.readouterr()
    assert main(["export", "mcap", str(sim_runs[1]), "--out", str(tmp_path / "x.mcap"),
                 "--codec", "h264"]) == 2
    assert "export mcap writes no video; leave out --codec" in capsys.readouterr().err


def test_an_export_without_stated_units_is_multinets_old_unit_range(exported,
                                                                    tmp_path: Path) -> None:
    """A multinet_car dataset that states no units is what `export lerobot` wrote before: read
    as [0, 1], and checked, so [-1, 1] values without their `info` are refused, not clipped."""
    import shutil

    from multinet.importers.common import SourceError

    ds = tmp_path / "ds"
    shutil.copytree(exported, ds)
    info = _json(ds, "meta/info.json")
    for name in CONTROLS:
        del info["features"][name]["info"]
    (ds / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(SourceError, match="robot_type multinet_car without units.*--steer-range"):
        plan_lerobot(ds, tmp_path / "runs")
