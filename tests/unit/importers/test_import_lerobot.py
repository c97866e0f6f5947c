"""LeRobot datasets written by lerobot's own LeRobotDataset (v3.0 video and images, v2.1 H.264)
import with the values and frames of tests/fixtures/make_fixtures/lerobot_spec.py."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from multinet import lerobot_format as fmt
from multinet.importers.lerobot import FeatureMap, LeRobotOptions, plan_lerobot, read_dataset
from multinet.ingest import fit_frame
from multinet.modes import BEHAVIORAL_NAMES, OperationMode
from multinet.runs import Run
from multinet.video_files import Mp4
from viewer.cli import main

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
sys.path.insert(0, str(FIXTURES / "make_fixtures"))
import lerobot_spec as spec  # noqa: E402

# (fixture, episode lengths, cameras (left, right) as spec camera numbers, intervention recorded)
DATASETS = {
    "lerobot_v30_video": (spec.V30_EPISODES, (0, 1), True),
    "lerobot_v21": (spec.V21_EPISODES, (0, 1), False),
    "lerobot_v30_images": (spec.V30_IMAGE_EPISODES, (0, 0), False),
}
# Measured on the fixtures (AV1 crf 30 and H.264 as lerobot encodes, 72x128): per-frame mean
# absolute error 1.2-1.7 levels, worst pixel 4 levels; bounds leave room for other decoders.
CODEC_MEAN, CODEC_MAX = 2.5, 10
# After the run's own fit to 94x168 and JPEG (quality 90) on top: per-frame mean up to 2.1.
RUN_MEAN = 3.0


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    runs = tmp_path_factory.mktemp("ws") / "runs"
    return {name: [p.write(None).path for p in plan_lerobot(FIXTURES / name, runs)]
            for name in DATASETS}


def _decoded(path: Path) -> list[np.ndarray]:
    with Mp4(path) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]


@pytest.mark.parametrize("video", [
    "lerobot_v30_video/videos/observation.images.left/chunk-000/file-000.mp4",
    "lerobot_v30_video/videos/observation.images.right/chunk-000/file-000.mp4",
    "lerobot_v21/videos/chunk-000/observation.images.left/episode_000001.mp4",
])
def test_codec_error_of_the_fixture_videos_is_bounded(video: str) -> None:
    """What the codec itself loses, measured against the frames lerobot was handed."""
    frames = _decoded(FIXTURES / video)
    camera = 1 if "right" in video else 0
    if "v21" in video:
        want = [spec.image(1, i, camera) for i in range(spec.V21_EPISODES[1])]
    else:
        want = [spec.image(e, i, camera) for e, n in enumerate(spec.V30_EPISODES)
                for i in range(n)]
    assert len(frames) == len(want)
    err = [np.abs(a.astype(int) - b) for a, b in zip(frames, want, strict=True)]
    assert max(e.mean() for e in err) < CODEC_MEAN
    assert max(e.max() for e in err) <= CODEC_MAX


@pytest.mark.parametrize("name", list(DATASETS))
def test_import_gives_the_fixture_values(imported, name: str) -> None:
    lengths, _, intervention = DATASETS[name]
    paths = imported[name]
    assert len(paths) == len(lengths)  # one run per episode
    for e, (path, n) in enumerate(zip(paths, lengths, strict=True)):
        with Run(path) as run:
            assert len(run) == n
            np.testing.assert_allclose(run.timestamps, np.arange(n) / spec.FPS, atol=1e-6)
            angle = np.array([spec.angle(e, i) for i in range(n)], np.float32)
            throttle = np.array([spec.throttle(e, i) for i in range(n)], np.float32)
            np.testing.assert_allclose(run.steer, (angle.astype(np.float64) + 1) / 2, atol=1e-7)
            np.testing.assert_allclose(run.motor, (throttle.astype(np.float64) + 1) / 2,
                                       atol=1e-7)
            tasks = [BEHAVIORAL_NAMES[b] for b in run.behavioral]
            assert tasks == [spec.task(e, i) for i in range(n)]
            if intervention:  # HG-DAgger: the policy drove, a human intervened
                want = [OperationMode.CORRECTIONAL if spec.intervention(e, i)
                        else OperationMode.AUTONOMOUS for i in range(n)]
            else:
                want = [OperationMode.EXPERT] * n
            assert run.operation.tolist() == [int(w) for w in want]


@pytest.mark.parametrize("name", list(DATASETS))
def test_import_gives_the_fixture_frames(imported, name: str) -> None:
    lengths, cameras, _ = DATASETS[name]
    for e, (path, n) in enumerate(zip(imported[name], lengths, strict=True)):
        with Run(path) as run:
            for side, camera in zip(("left", "right"), cameras, strict=True):
                sources = [fit_frame(spec.image(e, i, camera), (94, 168))[0].astype(int)
                           for i in range(n)]
                for i in range(n):
                    got = run.frame(i, side).astype(int)
                    errors = [np.abs(got - s).mean() for s in sources]
                    assert errors[i] < RUN_MEAN, (path.name, side, i, errors[i])
                    assert int(np.argmin(errors)) == i  # it is this frame, not a neighbour


def test_metadata_of_both_versions(imported) -> None:
    v3 = read_dataset(FIXTURES / "lerobot_v30_video")
    v2 = read_dataset(FIXTURES / "lerobot_v21")
    assert (v3.version, v2.version) == ("v3.0", "v2.1")
    # v3.0: both episodes in one file, the second starting one second into each video
    parts = [e.videos["observation.images.left"] for e in v3.episodes]
    assert parts[0].path == parts[1].path
    assert parts[1].from_s == pytest.approx(spec.V30_EPISODES[0] / spec.FPS)
    # v2.1: one file per episode, named by the templates lerobot 0.3 wrote
    assert len({e.videos["observation.images.left"].path for e in v2.episodes}) == 2
    info = json.loads((FIXTURES / "lerobot_v21/meta/info.json").read_text())
    assert (info["data_path"], info["video_path"]) == (fmt.DATA_PATH_V21, fmt.VIDEO_PATH_V21)
    with Run(imported["lerobot_v30_images"][0]) as run:
        assert run.attrs["stereo"] == False  # noqa: E712 - an HDF5 bool
        assert run.attrs["car"] == "donkeycar"


def test_chosen_features_ranges_and_task_map(tmp_path: Path) -> None:
    opts = LeRobotOptions(behavioral_map={"direct": "follow", "furtive": "direct"})
    features = FeatureMap(steer="observation.state:1", motor="observation.state:angle",
                          mono=True)
    (plan,) = [p for p in plan_lerobot(FIXTURES / "lerobot_v21", tmp_path, features=features,
                                       options=opts)][:1]
    with Run(plan.write(None).path) as run:
        n = len(run)
        np.testing.assert_allclose(
            run.steer, (np.float32([spec.throttle(0, i) for i in range(n)]) + 1) / 2, atol=1e-7)
        assert set(run.behavioral.tolist()) == {BEHAVIORAL_NAMES.index("follow")}
        assert run.attrs["stereo"] == False  # noqa: E712


def test_mode_from_none(tmp_path: Path) -> None:
    opts = LeRobotOptions(mode_from="none", default_behavioral=2)
    plan = plan_lerobot(FIXTURES / "lerobot_v30_images", tmp_path / "a", options=opts)[0]
    with Run(plan.write(None).path) as run:
        assert set(run.behavioral.tolist()) == {2}


def test_list_shows_features_tasks_and_map(capsys) -> None:
    assert main(["import", "lerobot", "--list", str(FIXTURES / "lerobot_v30_video")]) == 0
    out = capsys.readouterr().out
    assert "LeRobot v3.0, 20 fps, robot donkeycar, 2 episode(s), 36 frames" in out
    assert "action" in out and "float32 [2] [angle, throttle]" in out
    assert "tasks: 0=direct; 1=follow; 2=furtive" in out
    assert "map: steer=action:angle, motor=action:throttle, left=observation.images.left, " \
           "right=observation.images.right, operation=intervention, behavioral=task" in out


def test_cli_import_writes_valid_runs(tmp_path: Path, capsys) -> None:
    assert main(["import", "lerobot", str(FIXTURES / "lerobot_v21"), "--out", str(tmp_path),
                 "--name", "car"]) == 0
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == \
        ["car_episode0.h5", "car_episode1.h5"]
    assert "14 frames" in capsys.readouterr().out
    assert main(["validate", str(tmp_path / "runs")]) == 0
