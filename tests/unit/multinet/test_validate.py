"""validate() names every problem of a run file; each broken file here is made with plain h5py."""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from multinet.runs import Run, encode_jpeg
from multinet.validate import validate

Edit = Callable[[h5py.File], None]
_NAMES = itertools.count()  # several broken files in one test's folder


def _broken(make_run: Callable[..., Path], edit: Edit, encoding: str = "raw", n: int = 12) -> Path:
    path = make_run(n=n, encoding=encoding, name=f"run{next(_NAMES)}.h5")
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def _replace(key: str, data: np.ndarray) -> Edit:
    """Swap a dataset for another (keeping its attributes), as a faulty importer would write it."""

    def edit(f: h5py.File) -> None:
        attrs = dict(f[key].attrs)
        del f[key]
        f.create_dataset(key, data=data).attrs.update(attrs)

    return edit


def _set(key: str, index: int, value: float) -> Edit:
    def edit(f: h5py.File) -> None:
        values = f[key][...]
        values[index] = value
        f[key][...] = values

    return edit


def _delete(key: str) -> Edit:
    return lambda f: f.__delitem__(key)


def _one(problems: list[str], *fragments: str) -> str:
    """The single problem reported, checked to contain every fragment."""
    assert len(problems) == 1, problems
    for fragment in fragments:
        assert fragment in problems[0], (fragment, problems[0])
    return problems[0]


@pytest.mark.parametrize("encoding", ["raw", "jpeg"])
def test_a_written_run_is_valid(make_run, encoding: str) -> None:
    assert validate(make_run(n=20, encoding=encoding)) == []


def test_a_run_written_with_plain_h5py_is_valid(tmp_path: Path) -> None:
    """The recipe in docs/FORMAT.md: another tool can write runs without multinet."""
    n, path = 5, tmp_path / "plain.h5"
    frames = [np.full((94, 168, 3), 20 * i, np.uint8) for i in range(n)]
    jpegs = [encode_jpeg(img) for img in frames]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in jpegs])]).astype(np.int64)
    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "multinet-run", "format_version": 1, "run_id": "plain-1",
                        "frame_rate": 30.0, "source": "plain h5py"})
        cam = f.create_group("camera")
        cam.attrs.update({"encoding": "jpeg", "height": 94, "width": 168})
        for side in ("left", "right"):
            cam[side] = np.frombuffer(b"".join(jpegs), np.uint8)
            cam[f"{side}_offsets"] = offsets
        cam["timestamp"] = np.arange(n) / 30.0
        f["control/steer"] = np.full(n, 0.5, np.float32)
        f["control/motor"] = np.full(n, 0.5, np.float32)
        f["mode/behavioral"] = np.zeros(n, np.uint8)
        f["mode/operation"] = np.zeros(n, np.uint8)
        f["mode/behavioral"].attrs["names"] = json.dumps(["direct", "follow", "furtive"])
        f["mode/operation"].attrs["names"] = json.dumps(["expert", "autonomous", "correctional"])
    assert validate(path) == []
    with Run(path) as run:
        assert len(run) == n and abs(int(run.frame(3, "right")[0, 0, 0]) - 60) <= 2


def test_no_such_file(tmp_path: Path) -> None:
    _one(validate(tmp_path / "nope.h5"), "no such file")


def test_not_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "notes.h5"
    path.write_text("these are not frames")
    _one(validate(path), "not an HDF5 file")


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.999])
def test_truncated_file(make_run, keep: float) -> None:
    path = make_run(n=30, encoding="jpeg")
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    _one(validate(path), "truncated")


def test_header_cut_off(make_run) -> None:
    path = make_run(n=3)
    path.write_bytes(path.read_bytes()[:4])
    _one(validate(path), "not an HDF5 file")


@pytest.mark.parametrize(
    "key",
    ["camera/left", "camera/right", "camera/timestamp", "control/steer", "control/motor",
     "mode/behavioral", "mode/operation"],
)
def test_missing_dataset(make_run, key: str) -> None:
    _one(validate(_broken(make_run, _delete(key))), f"missing dataset /{key}")


def test_missing_offsets(make_run) -> None:
    path = _broken(make_run, _delete("camera/left_offsets"), "jpeg")
    _one(validate(path), "missing dataset /camera/left_offsets")


def test_missing_camera_group(make_run) -> None:
    problems = validate(_broken(make_run, _delete("camera")))
    assert "missing group /camera" in problems and "missing dataset /camera/timestamp" in problems


@pytest.mark.parametrize(
    "key, data, fragment",
    [
        ("control/steer", np.full((12, 2), 0.5, np.float32), "expected 1-D, found shape (12, 2)"),
        ("control/motor", np.full(12, 1, np.int32), "expected float, found int32"),
        ("mode/behavioral", np.zeros(12, np.float32), "expected unsigned int, found float32"),
        ("mode/operation", np.zeros(12, np.int8), "expected unsigned int, found int8"),
        ("camera/timestamp", np.arange(12, dtype=np.int64), "expected float, found int64"),
        ("camera/left", np.zeros((12, 50, 60, 3), np.uint8),
         "expected uint8 (N, 94, 168, 3), found uint8 (12, 50, 60, 3)"),
        ("camera/right", np.zeros((12, 94, 168, 3), np.float32), "found float32"),
    ],
)
def test_wrong_shape_or_dtype(make_run, key: str, data: np.ndarray, fragment: str) -> None:
    _one(validate(_broken(make_run, _replace(key, data))), f"/{key}", fragment)


def test_jpeg_stream_of_the_wrong_type(make_run) -> None:
    path = _broken(make_run, _replace("camera/left", np.zeros((5, 4), np.int16)), "jpeg")
    _one(validate(path), "/camera/left", "1-D uint8 JPEG byte stream")


def test_jpeg_stream_cut_short(make_run) -> None:
    def cut(f: h5py.File) -> None:
        stream = f["camera/right"][...]
        _replace("camera/right", stream[:-100])(f)

    _one(validate(_broken(make_run, cut, "jpeg")), "/camera/right", "truncated or padded")


def test_offsets_not_increasing(make_run) -> None:
    _one(validate(_broken(make_run, _set("camera/left_offsets", 3, 0), "jpeg")),
         "/camera/left_offsets", "start at 0 and increase")


def test_damaged_jpeg_frame(make_run) -> None:
    def damage(f: h5py.File) -> None:
        off = f["camera/left_offsets"][...]
        _set("camera/left", int(off[5]), 0)(f)  # frame 5 loses its SOI marker

    _one(validate(_broken(make_run, damage, "jpeg")), "/camera/left",
         "1 frame(s) are not complete JPEG images (frames 5)")


def test_timestamps_not_increasing(make_run) -> None:
    _one(validate(_broken(make_run, _set("camera/timestamp", 7, 0.0))),
         "/camera/timestamp", "not strictly increasing", "first at frame 6")


def test_nan_in_a_signal(make_run) -> None:
    _one(validate(_broken(make_run, _set("control/steer", 4, np.nan))),
         "/control/steer", "NaN in 1 frame(s), first at frame 4")


def test_nan_timestamp(make_run) -> None:
    problems = validate(_broken(make_run, _set("camera/timestamp", 3, np.nan)))
    assert any("NaN" in p for p in problems)
    assert any("not strictly increasing" in p for p in problems)


@pytest.mark.parametrize("key, value", [("control/steer", 1.25), ("control/motor", -0.5)])
def test_signal_outside_unit_interval(make_run, key: str, value: float) -> None:
    _one(validate(_broken(make_run, _set(key, 9, value))),
         f"/{key}", "outside [0, 1]", "first at frame 9", f"{value:.3f}")


@pytest.mark.parametrize("key", ["mode/behavioral", "mode/operation"])
def test_mode_index_out_of_range(make_run, key: str) -> None:
    _one(validate(_broken(make_run, _set(key, 2, 3))),
         f"/{key}", "mode index >= 3", "first at frame 2")


def test_mode_names_missing_or_malformed(make_run) -> None:
    def no_names(f: h5py.File) -> None:
        del f["mode/behavioral"].attrs["names"]

    def bad_names(f: h5py.File) -> None:
        f["mode/operation"].attrs["names"] = "expert,autonomous"

    _one(validate(_broken(make_run, no_names)), "/mode/behavioral", "missing attribute names")
    _one(validate(_broken(make_run, bad_names)), "/mode/operation", "must be a JSON list")


def test_lengths_disagree(make_run) -> None:
    path = _broken(make_run, _replace("control/motor", np.full(9, 0.5, np.float32)))
    _one(validate(path), "lengths disagree", "/control/motor: 9", "/control/steer: 12")


def test_jpeg_camera_length_disagrees(make_run) -> None:
    def drop_last(f: h5py.File) -> None:
        off = f["camera/left_offsets"][...]
        stream = f["camera/left"][...]
        _replace("camera/left_offsets", off[:-1])(f)
        _replace("camera/left", stream[: off[-2]])(f)

    _one(validate(_broken(make_run, drop_last, "jpeg")), "lengths disagree", "/camera/left: 11")


def test_n_frames_attribute_disagrees(make_run) -> None:
    def lie(f: h5py.File) -> None:
        f.attrs["n_frames"] = 99

    _one(validate(_broken(make_run, lie)), "n_frames is 99", "hold 12 frames")


@pytest.mark.parametrize(
    "attr, value, fragment",
    [
        ("format", "something-else", "expected 'multinet-run'"),
        ("format_version", 2, "format_version is 2"),
        ("format_version", "one", "format_version is 'one'"),
        ("frame_rate", 0.0, "frame_rate must be positive"),
    ],
)
def test_bad_root_attributes(make_run, attr: str, value: object, fragment: str) -> None:
    def edit(f: h5py.File) -> None:
        f.attrs[attr] = value

    _one(validate(_broken(make_run, edit)), fragment)


def test_missing_root_attribute(make_run) -> None:
    def edit(f: h5py.File) -> None:
        del f.attrs["run_id"]

    _one(validate(_broken(make_run, edit)), "missing root attribute run_id")


def test_bad_camera_attributes(make_run) -> None:
    def no_encoding(f: h5py.File) -> None:
        f["camera"].attrs["encoding"] = "png"

    def no_height(f: h5py.File) -> None:
        del f["camera"].attrs["height"]

    _one(validate(_broken(make_run, no_encoding)), "encoding is 'png'")
    _one(validate(_broken(make_run, no_height)), "height and width must be integers")


def test_every_problem_is_listed_not_just_the_first(make_run) -> None:
    def many(f: h5py.File) -> None:
        _set("control/steer", 1, 2.0)(f)
        _set("control/motor", 2, np.nan)(f)
        _set("mode/behavioral", 3, 200)(f)
        _set("camera/timestamp", 5, -1.0)(f)
        del f["camera/right"]

    problems = validate(_broken(make_run, many))
    assert len(problems) == 5, problems
    for fragment in ("/control/steer", "/control/motor", "/mode/behavioral", "/camera/timestamp",
                     "missing dataset /camera/right"):
        assert any(fragment in p for p in problems), fragment


def test_empty_run(make_run) -> None:
    def empty(f: h5py.File) -> None:
        for key in ("camera/timestamp", "control/steer", "control/motor"):
            _replace(key, np.zeros(0, f[key].dtype))(f)
        for key in ("mode/behavioral", "mode/operation"):
            _replace(key, np.zeros(0, np.uint8))(f)
        for key in ("camera/left", "camera/right"):
            _replace(key, np.zeros((0, 94, 168, 3), np.uint8))(f)
        del f.attrs["n_frames"]

    _one(validate(_broken(make_run, empty)), "the run has no frames")
