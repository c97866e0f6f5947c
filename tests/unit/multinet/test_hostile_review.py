"""Hostile files found in review, each built here with plain h5py: a JSON scan that must stay
linear, partial files (a killed drive's) that must not reach outside themselves or allocate what
they merely declare, a 1-byte JPEG frame, and camera parameters that overflow."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from multinet.h5_safety import InvalidJsonError, json_depth, parse_json
from multinet.recovery import RecoveryError, recover_partial, whole_frames
from multinet.runs import Run, RunFormatError
from multinet.trajectory import CameraParams, ParamsError, run_geometry
from multinet.validate import validate
from tests.hostile_files import SECRET, Edit, replace, root_attr, write_plain

PARTIAL_NAME = ".r.h5.12345.0123abcd.partial"


@pytest.mark.timeout(20)
def test_an_unclosed_string_of_escapes_is_scanned_in_linear_time(tmp_path: Path) -> None:
    """`["` then `\\"` a million times: the old string-skipping regex took hours on this."""
    text = '["' + '\\"' * ((1 << 20) // 2 - 2)
    assert len(text) < 1 << 20
    assert json_depth(text) == 1
    with pytest.raises(InvalidJsonError, match="not valid JSON"):
        parse_json(text)
    assert json_depth("[" * 1_000_000, limit=32) == 33  # stops as soon as it is too deep
    path = write_plain(tmp_path / "escapes.h5", edit=root_attr(text))
    assert isinstance(validate(path), list)  # it returns: refused or kept as text
    try:
        with Run(path) as run:
            assert len(run) == 3
    except RunFormatError:
        pass


def _partial(folder: Path, edit: Edit | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return write_plain(folder / PARTIAL_NAME, edit=edit, outside=folder / "outside")


def _secret_stream(f: h5py.File, folder: Path) -> None:
    """/camera/left stored in a file outside: valid JPEGs whose comment segment holds the
    secret, so a run built from it validates."""
    com = b"\xff\xfe" + (len(SECRET) + 2).to_bytes(2, "big") + SECRET
    off = f["camera/left_offsets"][...]
    stream = f["camera/left"][...].tobytes()
    frames = [stream[a:b] for a, b in zip(off[:-1], off[1:], strict=True)]
    data = b"".join(fr[:2] + com + fr[2:] for fr in frames)
    outside = folder / "stream.bin"
    outside.write_bytes(data)
    del f["camera/left"], f["camera/left_offsets"]
    f.create_dataset("camera/left", shape=(len(data),), dtype=np.uint8,
                     external=[(str(outside), 0, len(data))])
    f["camera/left_offsets"] = np.concatenate([[0], np.cumsum([len(fr) + len(com)
                                                                for fr in frames])])


def _published_secret(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.is_file() and SECRET[:40] in p.read_bytes()]


def test_a_partial_with_external_storage_is_refused_before_reading(tmp_path: Path) -> None:
    partial = _partial(tmp_path, _secret_stream)
    with h5py.File(partial, "r") as f:  # followed, plain h5py reads the secret
        assert SECRET[:40] in f["camera/left"][...].tobytes()
    with pytest.raises(RecoveryError, match="stored in other files") as e:
        recover_partial(partial)
    assert "\n" not in str(e.value)
    assert partial.exists() and not list(tmp_path.glob("*.h5"))
    assert not list(tmp_path.glob(".*.recovering"))
    assert _published_secret(tmp_path) == []


def test_a_symlinked_partial_is_refused(tmp_path: Path) -> None:
    (tmp_path / "elsewhere").mkdir()
    target = write_plain(tmp_path / "elsewhere" / "run.h5")
    partial = tmp_path / PARTIAL_NAME
    partial.symlink_to(target)
    with pytest.raises(RecoveryError, match="symbolic link"):
        recover_partial(partial)
    assert partial.is_symlink() and target.exists() and not (tmp_path / "r.h5").exists()


def test_a_partial_whose_mode_names_are_a_bomb_is_refused(tmp_path: Path) -> None:
    def bomb(f: h5py.File, folder: Path) -> None:
        f["mode/behavioral"].attrs["names"] = "[" * 100_000 + "]" * 100_000

    partial = _partial(tmp_path, bomb)
    with pytest.raises(RecoveryError, match="nested more than 32 deep"):
        recover_partial(partial)
    assert partial.exists() and not (tmp_path / "r.h5").exists()


def _raw(height: int, width: int, frames: int | None = None, chunk: tuple[int, ...] | None = None,
         pixels: bool = True) -> Edit:
    """Raw frames of `height` x `width`, `frames` declared (default: as many as the signals)."""
    def edit(f: h5py.File, folder: Path) -> None:
        n = len(f["camera/timestamp"])
        f["camera"].attrs.update({"encoding": "raw", "height": height, "width": width})
        for side in ("left", "right"):
            del f[f"camera/{side}"], f[f"camera/{side}_offsets"]
            ds = f.create_dataset(
                f"camera/{side}", shape=(frames or n, height, width, 3), dtype=np.uint8,
                maxshape=(None, height, width, 3), chunks=chunk or (1, height, width, 3),
                compression="lzf")
            if pixels:
                ds[:n] = np.full((n, height, width, 3), 90, np.uint8)

    return edit


def test_a_raw_partial_that_declares_huge_frames_is_refused(tmp_path: Path) -> None:
    partial = _partial(tmp_path / "side", _raw(100_000, 8, chunk=(1, 1024, 8, 3), pixels=False))
    with pytest.raises(RecoveryError, match="frames of 100000x8 pixels; a run has 1..8192"):
        recover_partial(partial)
    assert partial.exists()

    def many(f: h5py.File, folder: Path) -> None:  # 1000 frames of 4096x4096: 100 GB declared
        for key in ("camera/timestamp", "control/steer", "control/motor", "mode/behavioral",
                    "mode/operation"):
            dtype = f[key].dtype
            values = np.arange(1000) / 30 if key == "camera/timestamp" else np.zeros(1000)
            replace(key, values.astype(dtype) + (0.5 if key.startswith("control") else 0))(
                f, folder)
        _raw(4096, 4096, chunk=(1, 64, 64, 3), pixels=False)(f, folder)

    partial = _partial(tmp_path / "many", many)
    size = partial.stat().st_size
    with h5py.File(partial, "r") as f:
        n, declared = whole_frames(f, size)
    assert declared == 1000 and n * 2 * 4096 * 4096 * 3 <= 100 * size, (n, size)
    with pytest.raises(RecoveryError, match="no whole frame"):
        recover_partial(partial)


def test_a_raw_partial_within_limits_is_still_recovered(tmp_path: Path) -> None:
    partial = _partial(tmp_path, _raw(94, 168))
    done = recover_partial(partial)
    assert done.frames == 3 and validate(done.path) == []
    with Run(done.path) as run:
        assert int(run.frame(2, "right").mean()) == 90


def _one_byte_last_frame(f: h5py.File, folder: Path) -> None:
    for side in ("left", "right"):
        off = f[f"camera/{side}_offsets"][...]
        stream = f[f"camera/{side}"][...].tobytes()[: off[2]] + b"\xff"
        replace(f"camera/{side}", np.frombuffer(stream, np.uint8))(f, folder)
        replace(f"camera/{side}_offsets", np.array([0, off[1], off[2], off[2] + 1]))(f, folder)


def test_a_one_byte_jpeg_frame_is_named_not_a_traceback(tmp_path: Path) -> None:
    path = write_plain(tmp_path / "tiny.h5", edit=_one_byte_last_frame)
    problems = validate(path)
    assert any("/camera/left: a frame of 1 byte(s), fewer than the 4" in p for p in problems), \
        problems
    with Run(path) as run, pytest.raises(RunFormatError, match="a frame of 1 byte"):
        run.jpeg(2)


@pytest.mark.parametrize("camera", [{"width": 1e999}, {"height": float("inf")},
                                    {"width": 100_000}, {"height": 9000}],
                         ids=["width-1e999", "height-inf", "width-100000", "height-9000"])
def test_camera_sizes_that_overflow_or_are_huge_are_params_errors(camera: dict) -> None:
    assert json.loads('{"width": 1e999}')["width"] == float("inf")  # what a run's JSON gives
    with pytest.raises(ParamsError):
        CameraParams.from_attrs(camera)
    run = SimpleNamespace(attrs={"camera": camera}, width=168, height=94, frame_rate=30.0,
                          path=Path("run.h5"))
    with pytest.raises(ParamsError, match="run.h5: bad car/camera attributes"):
        run_geometry(run)
    assert CameraParams.from_attrs({"width": 8192, "height": 8192}).width == 8192
