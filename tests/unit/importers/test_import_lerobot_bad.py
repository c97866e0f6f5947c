"""Damaged LeRobot datasets: exit code 2 and one line naming the file and what is wrong, and no
run left behind; foreign task texts fall back to the default mode unless mapped."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from multinet.importers.lerobot import LeRobotOptions, plan_lerobot
from multinet.runs import Run
from viewer.cli import main

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
V3_DATA = "data/chunk-000/file-000.parquet"
V3_EPISODES = "meta/episodes/chunk-000/file-000.parquet"
V3_LEFT = "videos/observation.images.left/chunk-000/file-000.mp4"


def _copy(tmp_path: Path, name: str) -> Path:
    dst = tmp_path / "src" / name
    shutil.copytree(FIXTURES / name, dst)
    return dst


def _edit_info(ds: Path, **changes) -> None:
    info = json.loads((ds / "meta/info.json").read_text())
    info.update(changes)
    (ds / "meta/info.json").write_text(json.dumps(info))


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _fails(tmp_path: Path, ds: Path, capsys, *expected: str) -> str:
    """`import lerobot` exits 2 with one line holding each expected text; no run is left."""
    capsys.readouterr()
    ws = tmp_path / "ws"
    assert main(["import", "lerobot", str(ds), "--out", str(ws)]) == 2
    # the progress bar shares stderr; the error is the one line after it
    err = [ln for ln in capsys.readouterr().err.strip().splitlines()
           if ln.strip() and "frame/s]" not in ln]
    assert len(err) == 1 and err[0].startswith("multinet-view import: "), err
    for text in expected:
        assert text in err[0], (text, err[0])
    runs = ws / "runs"
    assert not runs.exists() or list(runs.iterdir()) == []
    return err[0]


def test_missing_meta(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    (ds / "meta/info.json").unlink()
    _fails(tmp_path, ds, capsys, str(ds / "meta/info.json"), "missing")


def test_missing_episode_table(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v21")
    (ds / "meta/episodes.jsonl").unlink()
    _fails(tmp_path, ds, capsys, "meta/episodes.jsonl", "missing")


@pytest.mark.parametrize("version", ["v2.0", "v1.6", None, 3])
def test_wrong_codebase_version(tmp_path: Path, capsys, version) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _edit_info(ds, codebase_version=version)
    _fails(tmp_path, ds, capsys, "meta/info.json", f"codebase_version {version!r}", "v2.1, v3.0")


def test_truncated_data_parquet(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _truncate(ds / V3_DATA)
    _fails(tmp_path, ds, capsys, str(ds / V3_DATA), "not a readable parquet file")


def test_truncated_episode_parquet(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _truncate(ds / V3_EPISODES, 0.8)
    _fails(tmp_path, ds, capsys, str(ds / V3_EPISODES), "not a readable parquet file")


def test_truncated_video(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _truncate(ds / V3_LEFT, 0.6)
    _fails(tmp_path, ds, capsys, "file-000.mp4")


def test_missing_video(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v21")
    video = ds / "videos/chunk-000/observation.images.right/episode_000001.mp4"
    video.unlink()
    _fails(tmp_path, ds, capsys, str(video), "missing")


@pytest.mark.parametrize("template", ["../outside/{chunk_index}-{file_index}.parquet",
                                      "/etc/{chunk_index}{file_index}.parquet"])
def test_data_path_escaping_the_dataset(tmp_path: Path, capsys, template: str) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    outside = tmp_path / "src" / "outside"
    outside.mkdir()
    shutil.copy(ds / V3_DATA, outside / "0-0.parquet")  # a readable file waits out there
    _edit_info(ds, data_path=template)
    _fails(tmp_path, ds, capsys, "data_path", "absolute or climbs out")


def test_video_symlinked_out_of_the_dataset(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    secret = tmp_path / "secret.mp4"
    shutil.move(ds / V3_LEFT, secret)
    (ds / V3_LEFT).symlink_to(secret)
    _fails(tmp_path, ds, capsys, "leads outside the source folder")


def test_episode_length_disagrees_with_its_rows(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v21")
    lines = (ds / "meta/episodes.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    first["length"] = 15
    (ds / "meta/episodes.jsonl").write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")
    _fails(tmp_path, ds, capsys, "episode_000000.parquet", "14 rows of episode 0",
           "says 15")


def test_unknown_feature_chosen(tmp_path: Path, capsys) -> None:
    capsys.readouterr()
    assert main(["import", "lerobot", str(FIXTURES / "lerobot_v21"), "--out", str(tmp_path),
                 "--steer", "action:yaw"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no element 'yaw'" in err[0] and "angle, throttle" in err[0]


def test_foreign_tasks_default_unless_mapped(tmp_path: Path) -> None:
    ds = _copy(tmp_path, "lerobot_v21")
    tasks = ["Keep left", "Follow the car", "Sneak"]
    (ds / "meta/tasks.jsonl").write_text("".join(
        json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(tasks)))
    plans = plan_lerobot(ds, tmp_path / "a", options=LeRobotOptions(default_behavioral=1))
    assert any("tasks do not name behavioral modes" in n for n in plans[0].notes)
    with Run(plans[0].write(None).path) as run:
        assert set(run.behavioral.tolist()) == {1}
    mapping = {"Keep left": "direct", "Follow the car": "follow", "Sneak": "furtive"}
    plans = plan_lerobot(ds, tmp_path / "b", options=LeRobotOptions(behavioral_map=mapping))
    with Run(plans[1].write(None).path) as run:  # episode 1: furtive (Sneak), then follow
        assert run.behavioral.tolist() == [2] * 8 + [1] * 2
    with pytest.raises(Exception, match="'Keep left' is not a behavioral mode"):
        plan_lerobot(ds, tmp_path / "c", options=LeRobotOptions(mode_from="task"))


def _image_cells(ds: Path, cell) -> None:
    """Rewrite the image column of the images fixture's data file, cell(i, old) -> new cell."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = ds / V3_DATA
    table = pq.read_table(path)
    key = "observation.images.front"
    cells = [cell(i, c) for i, c in enumerate(table[key].to_pylist())]
    i = table.schema.get_field_index(key)
    table = table.set_column(i, key, pa.array(cells, table.schema.field(key).type))
    pq.write_table(table, path)


def test_image_path_escaping_the_dataset(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_images")
    secret = tmp_path / "secret.png"
    secret.write_bytes((FIXTURES / "tub_v2/images/0_cam_image_array_.jpg").read_bytes())
    _image_cells(ds, lambda i, c: {"bytes": None, "path": "../../../secret.png"} if i == 3 else c)
    _fails(tmp_path, ds, capsys, "frame 3 of observation.images.front",
           "absolute or climbs out")


def test_image_that_is_no_image(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v30_images")
    _image_cells(ds, lambda i, c: {"bytes": b"not a png", "path": None} if i == 2 else c)
    _fails(tmp_path, ds, capsys, "frame 2 of observation.images.front",
           "cannot be read as an image")


def test_a_column_of_the_wrong_type(tmp_path: Path, capsys) -> None:
    """info.json says float32 [2], the parquet holds text: one line, not a traceback."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    ds = _copy(tmp_path, "lerobot_v30_video")
    table = pq.read_table(ds / V3_DATA)
    i = table.schema.get_field_index("action")
    table = table.set_column(i, "action", pa.array([["left", "fast"]] * table.num_rows))
    pq.write_table(table, ds / V3_DATA)
    _fails(tmp_path, ds, capsys, "lerobot_v30_video")


@pytest.mark.parametrize("template", ["data/{chunk_index.__class__}.parquet",
                                      "data/{chunk_index:999999999d}.parquet",
                                      "data/{secret}.parquet", "data/{chunk_index!r}.parquet"])
def test_path_template_with_other_fields(tmp_path: Path, capsys, template: str) -> None:
    ds = _copy(tmp_path, "lerobot_v30_video")
    _edit_info(ds, data_path=template)
    _fails(tmp_path, ds, capsys, "meta/info.json: data_path", "cannot be filled in")


def test_list_says_what_the_map_lacks(tmp_path: Path, capsys) -> None:
    ds = _copy(tmp_path, "lerobot_v21")
    info = json.loads((ds / "meta/info.json").read_text())
    for name in ("action", "observation.state"):
        info["features"][name]["names"] = ["yaw", "pitch"]
    (ds / "meta/info.json").write_text(json.dumps(info))
    assert main(["import", "lerobot", "--list", str(ds)]) == 0
    out = capsys.readouterr().out
    assert "map: incomplete" in out and "--steer FEATURE:NAME" in out and "[yaw, pitch]" in out


def _playlist(kind: str, entry: str) -> str:
    """An HLS playlist or an ffconcat list naming one part: FFmpeg's demuxers that open others."""
    if kind == "m3u8":
        return ("#EXTM3U\n#EXT-X-VERSION:3\n#EXT-X-TARGETDURATION:10\n#EXTINF:10.0,\n"
                f"{entry}\n#EXT-X-ENDLIST\n")
    return f"ffconcat version 1.0\nfile {entry}\n"


@pytest.mark.parametrize(("kind", "absolute"), [("m3u8", True), ("m3u8", False),
                                                 ("ffconcat", True), ("ffconcat", False),
                                                 ("mp4", True)])
def test_a_playlist_never_reads_a_video_outside(tmp_path: Path, capsys, kind: str,
                                                absolute: bool) -> None:
    """Issue 25: `video_path` ending in .m3u8 whose entry is `file:///abs/outside.mp4` or
    `../../outside.mp4` imported the outside video's frames with exit 0. Now every video is
    opened as MP4 from its own file: exit 2, one line naming it, no run. ("mp4": the same
    playlist under the layout's own .mp4 name.)"""
    ds = _copy(tmp_path, "lerobot_v30_video")
    outside = tmp_path / "outside.mp4"
    shutil.copy(ds / V3_LEFT, outside)
    if kind != "mp4":
        info = json.loads((ds / "meta/info.json").read_text())
        _edit_info(ds, video_path=info["video_path"].replace(".mp4", f".{kind}"))
    for cam in ("left", "right"):
        video = ds / V3_LEFT.replace("left", cam)
        video.unlink()
        depth = len(video.relative_to(tmp_path).parts) - 1
        entry = (f"file://{outside}" if kind == "m3u8" else str(outside)) if absolute \
            else "../" * depth + "outside.mp4"
        assert (video.parent / entry).resolve() == outside or absolute
        video.with_suffix(f".{kind}").write_text(_playlist("m3u8" if kind == "mp4" else kind,
                                                           entry))
    line = _fails(tmp_path, ds, capsys, f"file-000.{kind}", "not an MP4 video")
    assert str(outside) not in line


@pytest.mark.parametrize(("member", "why"), [("meta/info.json", "named pipe"),
                                             (V3_LEFT, "missing")])  # not a regular file
def test_a_fifo_in_the_dataset_is_refused_at_once(tmp_path: Path, capsys, member: str,
                                                  why: str) -> None:
    """A named pipe where a file is expected (a tar archive carries them): one line, no wait."""
    ds = _copy(tmp_path, "lerobot_v30_video")
    (ds / member).unlink()
    os.mkfifo(ds / member)
    _fails(tmp_path, ds, capsys, member, why)


def test_a_parquet_bomb_is_refused_by_its_declared_size(tmp_path: Path, capsys) -> None:
    """meta/tasks.parquet of a few hundred KB whose task column holds 1.1 GiB of one letter,
    written in 64 MiB row groups (zstd): refused from the footer's sizes, before pyarrow
    decompresses a page (it took the whole 1.1 GiB, and as much again for the Python text)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from multinet.importers.lerobot_dataset import MAX_PARQUET_BYTES

    ds = _copy(tmp_path, "lerobot_v30_video")
    path = ds / "meta/tasks.parquet"
    schema = pa.schema([("task_index", pa.int64()), ("task", pa.large_string())])
    text = "a" * (64 << 20)
    with pq.ParquetWriter(path, schema, compression="zstd") as w:
        for k in range(MAX_PARQUET_BYTES // len(text) + 2):
            w.write_table(pa.table({"task_index": [k], "task": [text]}, schema=schema))
    assert path.stat().st_size < 2 << 20
    _fails(tmp_path, ds, capsys, str(path), "declare", "not decompressed")
