"""Hostile tubs and bags through the real CLI: exit 2 with one line, nothing read from outside the
source folder, no run written. Each tub is a copy of the committed fixture, damaged here."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import zlib
from collections.abc import Callable
from pathlib import Path

import pytest

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
FIRST_IMAGE = "0_cam_image_array_.jpg"  # record 0 of tub_v2


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "viewer.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def _edit_record(tub: Path, index: int, edit: Callable[[dict], object]) -> None:
    """Replace record `index` of catalog_0 (records 0..19) with edit(record), written as JSON."""
    path = tub / "catalog_0.catalog"
    lines = path.read_text().splitlines()
    for k, line in enumerate(lines):
        if json.loads(line)["_index"] == index:
            new = edit(json.loads(line))
            lines[k] = new if isinstance(new, str) else json.dumps(new)
    path.write_text("\n".join(lines) + "\n")


def _manifest_line(tub: Path, n: int, text: bytes) -> None:
    lines = (tub / "manifest.json").read_bytes().splitlines()
    lines[n] = text
    (tub / "manifest.json").write_bytes(b"\n".join(lines) + b"\n")


def _png_header(width: int, height: int) -> bytes:
    """A PNG whose header declares width x height pixels: a few bytes, a decompression bomb."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """A private image beside the source folder (tmp/outside/private.jpg)."""
    folder = tmp_path / "outside"
    folder.mkdir()
    shutil.copy(FIXTURES / "tub_v2" / "images" / FIRST_IMAGE, folder / "private.jpg")
    return folder / "private.jpg"


def _refused(done: subprocess.CompletedProcess[str], *words: str) -> None:
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert "Traceback" not in done.stderr and done.stderr.count("\n") == 1, done.stderr
    for word in words:
        assert word in done.stderr, done.stderr


def _no_runs(ws: Path) -> None:
    runs = ws / "runs"
    assert not runs.exists() or list(runs.iterdir()) == [], list(runs.iterdir())


@pytest.mark.parametrize("how", ["relative", "absolute", "symlink"])
def test_a_tub_cannot_read_outside_itself(tub_copy, tmp_path: Path, outside: Path, how: str):
    tub = tub_copy("tub_v2")  # tmp/src/tub_v2: ../../../outside from images/ is tmp/outside
    if how == "relative":
        _edit_record(tub, 0, lambda r: {**r, "cam/image_array": "../../../outside/private.jpg"})
    elif how == "absolute":
        _edit_record(tub, 0, lambda r: {**r, "cam/image_array": str(outside)})
    else:
        (tub / "images" / FIRST_IMAGE).unlink()
        (tub / "images" / FIRST_IMAGE).symlink_to(outside)
    done = _cli("import", "donkeycar", tub, "--out", tmp_path / "ws")
    _refused(done, "record 0", "inside" if how != "symlink" else "outside the source folder")
    _no_runs(tmp_path / "ws")


def test_a_v1_tub_with_a_symlinked_record_is_refused(tub_copy, tmp_path: Path, outside: Path):
    tub = tub_copy("tub_v1")
    (tub / "record_1.json").unlink()
    (tmp_path / "outside" / "record.json").write_text(json.dumps(
        {"cam/image_array": "1_cam-image_array_.jpg", "user/angle": 0.9, "user/throttle": 0.25,
         "user/mode": "user", "behavior/label": None, "milliseconds": 0}))
    (tub / "record_1.json").symlink_to(tmp_path / "outside" / "record.json")
    _refused(_cli("import", "donkeycar", tub, "--out", tmp_path / "ws"), "outside the source")
    _no_runs(tmp_path / "ws")


def test_a_bag_folder_with_a_storage_file_outside_is_refused(tmp_path: Path):
    bag = tmp_path / "src" / "car_ros2_sqlite"
    shutil.copytree(FIXTURES / "car_ros2_sqlite", bag)
    (tmp_path / "outside").mkdir()
    db = bag / "car_ros2_sqlite.db3"
    shutil.move(db, tmp_path / "outside" / db.name)
    db.symlink_to(tmp_path / "outside" / db.name)
    done = _cli("import", "rosbag", bag, "--out", tmp_path / "ws", "--steer-range", "1000,2000",
                "--motor-range", "1000,2000")
    _refused(done, "outside the source folder")
    _no_runs(tmp_path / "ws")


HOSTILE: dict[str, tuple[Callable[[Path], None], str]] = {
    # ValueError: float("soon")
    "value": (lambda t: _edit_record(t, 1, lambda r: {**r, "_timestamp_ms": "soon"}),
              "_timestamp_ms is 'soon', expected a number"),
    # AttributeError: the catalogs line is a list, not an object
    "attribute": (lambda t: _manifest_line(t, 4, b'["catalog_0.catalog"]'),
                  "line 5 (catalogs) is ['catalog_0.catalog'], expected an object"),
    # RecursionError: a record nested 100,000 levels deep
    "recursion": (lambda t: _edit_record(t, 2, lambda r: "[" * 100_000 + "]" * 100_000),
                  "nested too deeply"),
    # UnicodeDecodeError: the manifest is not UTF-8
    "unicode": (lambda t: _manifest_line(t, 2, b'{"car": "\xff\xfe"}'), "not UTF-8"),
    # PIL UnidentifiedImageError: the first image is not an image
    "unidentified": (lambda t: (t / "images" / FIRST_IMAGE).write_bytes(b"not an image at all"),
                     "cannot be read as an image"),
    # PIL DecompressionBombError: 40,000 x 40,000 pixels declared in 100 bytes
    "bomb": (lambda t: (t / "images" / FIRST_IMAGE).write_bytes(_png_header(40_000, 40_000)),
             "image"),
    # below PIL's bomb limit, above any camera's frame: refused before decoding
    "large": (lambda t: (t / "images" / FIRST_IMAGE).write_bytes(_png_header(9_000, 9_000)),
              "larger than a camera frame can be"),
}


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_hostile_tubs_exit_2_with_one_line(tub_copy, tmp_path: Path, kind: str):
    damage, reason = HOSTILE[kind]
    tub = tub_copy("tub_v2")
    damage(tub)
    done = _cli("import", "donkeycar", tub, "--out", tmp_path / "ws")
    _refused(done, reason, str(tub))
    _no_runs(tmp_path / "ws")
    assert not any(p.name.endswith((".partial", ".tmp")) for p in tmp_path.rglob("*"))


def test_the_symlinks_inside_a_tub_still_import(tub_copy, tmp_path: Path):
    """A symlink that stays inside the tub is fine: only leaving the folder is refused."""
    tub = tub_copy("tub_v2")
    image = tub / "images" / FIRST_IMAGE
    os.replace(image, tub / "images" / "first.jpg")
    image.symlink_to("first.jpg")
    done = _cli("import", "donkeycar", tub, "--out", tmp_path / "ws")
    assert done.returncode == 0, done.stderr
    assert len(list((tmp_path / "ws" / "runs").glob("*.h5"))) == 2


def _bag_with_a_bomb(path: Path) -> Path:
    """A real ROS2 bag (rosbags' writer) whose compressed camera frames are PNG bombs."""
    import numpy as np
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    bomb = np.frombuffer(_png_header(40_000, 40_000), np.uint8)
    with Writer(path, version=9) as w:
        cam = w.add_connection("/camera/image/compressed", "sensor_msgs/msg/CompressedImage",
                               typestore=store)
        signals = {t: w.add_connection(t, "std_msgs/msg/Float32", typestore=store)
                   for t in ("/steer", "/motor")}
        for k in range(5):
            t_ns = 100 * 10**9 + k * 10**8
            msg = store.types["sensor_msgs/msg/CompressedImage"](
                header=Header(stamp=Time(sec=100, nanosec=k * 10**8), frame_id="cam"),
                format="png", data=bomb)
            w.write(cam, t_ns, store.serialize_cdr(msg, msg.__msgtype__))
            for conn in signals.values():
                m = store.types["std_msgs/msg/Float32"](data=0.0)
                w.write(conn, t_ns, store.serialize_cdr(m, m.__msgtype__))
    return path


def test_a_bag_of_decompression_bombs_exits_2(tmp_path: Path):
    bag = _bag_with_a_bomb(tmp_path / "src" / "bombs")
    done = _cli("import", "rosbag", bag, "--out", tmp_path / "ws")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if ln.startswith("multinet-view import:")]
    assert len(errors) == 1 and "DecompressionBombError" in errors[0], done.stderr  # (and a bar)
    _no_runs(tmp_path / "ws")
