"""Hostile run files, each built here with plain h5py: the reader refuses them before reading a
byte outside the file, `validate` names the reason, and no bomb reaches a recursive parser."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from multinet.h5_safety import UnsafeFileError, json_depth, parse_json
from multinet.runs import Run, RunFormatError, encode_jpeg
from multinet.validate import validate
from tests.hostile_files import (
    SECRET,
    Edit,
    external_link,
    external_storage,
    huge_timestamps,
    replace,
    root_attr,
    soft_link,
    virtual_dataset,
    write_plain,
)


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (external_storage, "stored in other files"),
        (external_link, "an external link to"),
        (virtual_dataset, "a virtual dataset"),
        (soft_link, "a soft link to /camera/left"),
    ],
    ids=["external-storage", "external-link", "virtual", "soft-link"],
)
def test_storage_or_links_outside_the_file_are_refused(tmp_path: Path, edit: Edit,
                                                       fragment: str) -> None:
    path = write_plain(tmp_path / "hostile.h5", edit=edit)
    with h5py.File(path, "r") as f:  # without the check, plain h5py reads the outside bytes
        if edit is not soft_link:
            assert SECRET[:20] in f["camera/left"][...].tobytes()
    problems = validate(path)
    assert problems and all("a run file" in p for p in problems), problems
    assert any(fragment in p for p in problems), problems
    with pytest.raises(RunFormatError, match=fragment):
        Run(path)


def test_user_block_is_refused(tmp_path: Path) -> None:
    path = write_plain(tmp_path / "userblock.h5", userblock=512)
    with open(path, "r+b") as fh:  # a second file hidden where HDF5 does not look
        fh.write(encode_jpeg(np.zeros((8, 8, 3), np.uint8))[:500])
    assert h5py.is_hdf5(path)
    problems = validate(path)
    assert len(problems) == 1 and "512-byte user block" in problems[0], problems
    with pytest.raises(RunFormatError, match="user block"):
        Run(path)


def test_deep_groups_and_hard_link_cycles_are_walked_without_recursion(tmp_path: Path) -> None:
    def tangle(f: h5py.File, folder: Path) -> None:
        g = f.create_group("/".join(["extra"] * 1500))  # deeper than Python's recursion limit
        g["back"] = f["extra"]  # a hard-link cycle
        g["data"] = np.arange(3)

    path = write_plain(tmp_path / "tangle.h5", edit=tangle)
    assert validate(path) == []
    with Run(path) as run:
        assert len(run) == 3


@pytest.mark.parametrize(
    "value, fragment",
    [
        ("[" * 100_000 + "]" * 100_000, "JSON nested more than 32 deep"),
        ("{\"a\":" * 1000 + "1" + "}" * 1000, "JSON nested more than 32 deep"),
        ("[" + "1," * 600_000 + "1]", "1200003 characters, over 1048576"),
        (np.zeros(100_000, np.float64), "too large"),
    ],
    ids=["bracket-bomb", "object-bomb", "huge-json", "huge-array"],
)
def test_attribute_bombs_are_refused_with_the_limit(tmp_path: Path, value: object,
                                                    fragment: str) -> None:
    path = write_plain(tmp_path / "bomb.h5", edit=root_attr(value))
    problems = validate(path)  # how fast: benchmarks/refusal_bench.py
    assert len(problems) == 1 and fragment in problems[0], problems
    assert "root attribute 'car'" in problems[0] or "attribute 'car'" in problems[0]
    with pytest.raises(RunFormatError, match=fragment):
        Run(path)


def test_many_root_attributes_are_refused(tmp_path: Path) -> None:
    def many(f: h5py.File, folder: Path) -> None:
        for k in range(300):
            f.attrs[f"a{k}"] = k

    def heavy(f: h5py.File, folder: Path) -> None:
        for k in range(6):
            f.attrs[f"text{k}"] = "x" * 900_000

    path = write_plain(tmp_path / "many.h5", edit=many)
    assert validate(path) == ["305 root attributes, more than the 256 a reader accepts"]
    with pytest.raises(RunFormatError, match="305 root attributes"):
        Run(path)
    assert any("more than the 4194304 bytes" in p
               for p in validate(write_plain(tmp_path / "heavy.h5", edit=heavy)))


def test_small_json_attributes_still_decode(tmp_path: Path) -> None:
    path = write_plain(tmp_path / "car.h5", edit=root_attr(json.dumps({"wheelbase": [0.26]})))
    with Run(path) as run:
        assert run.attrs["car"] == {"wheelbase": [0.26]}
    assert validate(path) == []


def test_huge_declared_shape_is_refused_before_reading(tmp_path: Path) -> None:
    """10^12 timestamps declared cost a few bytes on disk and a MemoryError to read."""
    path = write_plain(tmp_path / "huge_shape.h5", edit=huge_timestamps)
    problems = validate(path)
    assert any("1000000000000 frames declared, more than the 10000000" in p for p in problems)
    with pytest.raises(RunFormatError, match="1000000000000"):
        Run(path)


def _steer_declared_huge(f: h5py.File, folder: Path) -> None:
    del f["control/steer"]
    f.create_dataset("control/steer", shape=(10**12,), maxshape=(None,), dtype=np.float32,
                     chunks=(4096,))


def _names(value: str) -> Edit:
    def edit(f: h5py.File, folder: Path) -> None:
        f["mode/behavioral"].attrs["names"] = value

    return edit


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (_names(json.dumps([0, 1, 2])), "/mode/behavioral: attribute names must list 1..255"),
        (_names(json.dumps([])), "/mode/behavioral: attribute names must list"),
        (replace("control/steer", np.array([b"left", b"right", b"up"])),
         "/control/steer: expected float, found |S5"),
        (_steer_declared_huge, "/control/steer: 1000000000000 frames declared"),
        (replace("camera/left_offsets", np.array([0, 10], np.int64)),
         "lengths disagree: /camera/left: 1, /camera/right: 3"),
        (replace("control/motor", np.full(2, 0.5, np.float32)),
         "lengths disagree"),
        (replace("camera/timestamp", np.zeros((3, 2))), "/camera/timestamp: expected 1-D"),
    ],
    ids=["names-ints", "names-empty", "steer-string", "steer-1e12", "short-offsets",
         "short-signal", "timestamp-2d"],
)
def test_layout_faults_that_were_500s_are_named(tmp_path: Path, edit: Edit, fragment: str) -> None:
    path = write_plain(tmp_path / "bad.h5", edit=edit)
    problems = validate(path)
    assert any(fragment in p for p in problems), problems
    with pytest.raises(RunFormatError, match="not a valid run"):
        Run(path)


def test_a_frame_that_declares_a_larger_image_is_never_decoded(tmp_path: Path) -> None:
    """A 2000x2000 JPEG (a few KB, 12 MB decoded) in a run that declares 94x168."""
    big = encode_jpeg(np.zeros((2000, 2000, 3), np.uint8), quality=10)

    def bomb(f: h5py.File, folder: Path) -> None:
        off = f["camera/left_offsets"][...]
        stream = f["camera/left"][...].tobytes()
        data = big + stream[off[1]:]
        replace("camera/left", np.frombuffer(data, np.uint8))(f, folder)
        replace("camera/left_offsets", np.concatenate([[0], off[1:] - off[1] + len(big)]))(
            f, folder)

    path = write_plain(tmp_path / "decode_bomb.h5", edit=bomb)
    problems = validate(path)
    assert len(problems) == 1 and "are not 94x168 JPEG images" in problems[0], problems
    assert "(frames 0)" in problems[0]
    with Run(path) as run:
        with pytest.raises(RunFormatError, match="is a 2000x2000 JPEG, the run declares 94x168"):
            run.jpeg(0)
        with pytest.raises(RunFormatError, match="2000x2000"):
            run.frame(0)
        assert run.frame(1).shape == (94, 168, 3)  # the other frames still read


def test_a_frame_larger_than_its_size_allows_is_refused(tmp_path: Path) -> None:
    def padded(f: h5py.File, folder: Path) -> None:
        off = f["camera/left_offsets"][...]
        stream = f["camera/left"][...].tobytes()
        pad = 2 << 20
        first = stream[: off[1] - 2] + b"\0" * pad + stream[off[1] - 2 : off[1]]
        replace("camera/left", np.frombuffer(first + stream[off[1]:], np.uint8))(f, folder)
        replace("camera/left_offsets", np.concatenate([[0], off[1:] + pad]))(f, folder)

    path = write_plain(tmp_path / "padded.h5", edit=padded)
    problems = validate(path)
    assert len(problems) == 1 and "more than the 1095952 its size allows" in problems[0], problems
    with Run(path) as run, pytest.raises(RunFormatError, match="its size allows"):
        run.jpeg(1)


def test_raw_chunks_too_large_to_decompress_are_refused(tmp_path: Path) -> None:
    def chunky(f: h5py.File, folder: Path) -> None:
        f["camera"].attrs["encoding"] = "raw"
        for side in ("left", "right"):
            del f[f"camera/{side}"], f[f"camera/{side}_offsets"]
            f.create_dataset(f"camera/{side}", shape=(3, 94, 168, 3), dtype=np.uint8,
                             maxshape=(None, 94, 168, 3), chunks=(2000, 94, 168, 3),
                             compression="lzf")

    path = write_plain(tmp_path / "chunky.h5", edit=chunky)
    problems = validate(path)
    assert any("chunks of 94752000 bytes" in p for p in problems), problems
    with pytest.raises(RunFormatError, match="chunks of"):
        Run(path)


def test_camera_size_limits(tmp_path: Path) -> None:
    def giant(f: h5py.File, folder: Path) -> None:
        f["camera"].attrs.update({"height": 100_000, "width": 100_000})

    path = write_plain(tmp_path / "giant.h5", edit=giant)
    assert any("frames of 100000x100000 pixels" in p for p in validate(path))
    with pytest.raises(RunFormatError, match="100000x100000"):
        Run(path)


def test_extra_dataset_declaring_terabytes_is_refused(tmp_path: Path) -> None:
    def world(f: h5py.File, folder: Path) -> None:
        f.create_dataset("world/path", shape=(10**11, 2), maxshape=(None, 2), dtype=np.float64,
                         chunks=(4096, 2))

    path = write_plain(tmp_path / "world.h5", edit=world)
    with Run(path) as run, pytest.raises(RunFormatError, match="dataset /world/path declares"):
        run.dataset("world/path")


def test_json_limits_count_brackets_outside_strings_only() -> None:
    assert json_depth('["[[[[", {"a": "}}}}"}]') == 2
    assert parse_json('{"a": [1, {"b": "[[["}]}') == {"a": [1, {"b": "[[["}]}
    with pytest.raises(UnsafeFileError, match="nested more than 32 deep"):
        parse_json("[" * 33 + "]" * 33)
    with pytest.raises(UnsafeFileError, match="not valid JSON"):
        parse_json("[1, 2")
