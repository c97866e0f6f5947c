"""The run file, format v1: writer, lazy reader, and plain-h5py readability, on real files."""

from __future__ import annotations

import json
import multiprocessing
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

from multinet.runs import (
    FORMAT_NAME,
    FORMAT_VERSION,
    Run,
    RunFormatError,
    RunWriter,
    decode_jpeg,
    encode_jpeg,
    list_runs,
)
from tests.conftest import known_frame


def _write(path: Path, n: int, **kwargs: object) -> Path:
    with RunWriter(path, source="test", **kwargs) as w:  # type: ignore[arg-type]
        for i in range(n):
            w.append(known_frame(i, 0), known_frame(i, 1), timestamp=i / 30, steer=i / (n - 1),
                     motor=0.6, behavioral=i % 3, operation=(i // 10) % 3)
    return path


def _close_to(a: np.ndarray, b: np.ndarray, tol: int) -> bool:
    return int(np.abs(a.astype(int) - b.astype(int)).max()) <= tol


@pytest.mark.parametrize("encoding, tol", [("raw", 0), ("jpeg", 4)])
def test_round_trip_frames_and_signals(tmp_path: Path, encoding: str, tol: int) -> None:
    # block=16 with 50 frames: several flushes and a partial last block
    path = _write(tmp_path / "r.h5", 50, encoding=encoding, block=16)
    with Run(path) as run:
        assert len(run) == 50 and run.encoding == encoding
        assert (run.height, run.width) == (94, 168)
        for i in (0, 17, 31, 49, -1):
            for cam, c in (("left", 0), ("right", 1)):
                got = run.frame(i, cam)
                assert got.shape == (94, 168, 3) and got.dtype == np.uint8
                assert _close_to(got, known_frame(i % 50, c), tol), (encoding, i, cam)
        np.testing.assert_array_equal(run.timestamps, np.arange(50) / 30)
        np.testing.assert_array_equal(run.steer, (np.arange(50) / 49).astype(np.float32))
        np.testing.assert_array_equal(run.motor, np.full(50, 0.6, np.float32))
        np.testing.assert_array_equal(run.behavioral, np.arange(50) % 3)
        np.testing.assert_array_equal(run.operation, (np.arange(50) // 10) % 3)
        assert run.behavioral_names == ("direct", "follow", "furtive")
        assert run.operation_names == ("expert", "autonomous", "correctional")
        assert run.attrs["format"] == FORMAT_NAME and run.attrs["format_version"] == FORMAT_VERSION
        assert run.attrs["n_frames"] == 50 and run.frame_rate == 30.0
        assert run.attrs["source"] == "test" and len(run.run_id) == 32
        assert not run.steer.flags.writeable  # signals are shared; nobody edits them in place


def test_frame_index_out_of_range(make_run) -> None:
    with Run(make_run(n=5)) as run:
        with pytest.raises(IndexError, match="frame 5 out of range for a run of 5 frames"):
            run.frame(5)
        with pytest.raises(IndexError):
            run.frame(-6)


def test_jpeg_bytes_are_served_without_reencoding(tmp_path: Path) -> None:
    path = _write(tmp_path / "j.h5", 12, encoding="jpeg")
    with Run(path) as run, h5py.File(path) as f:
        off = f["camera/left_offsets"][...]
        stored = f["camera/left"][off[7] : off[8]].tobytes()
        assert run.jpeg(7, "left") == stored
        assert stored[:2] == b"\xff\xd8" and stored[-2:] == b"\xff\xd9"


def test_raw_run_serves_jpeg_too(make_run) -> None:
    with Run(make_run(n=3)) as run:
        assert _close_to(decode_jpeg(run.jpeg(2, "right")), known_frame(2, 1), 4)


def test_readable_with_plain_h5py(tmp_path: Path) -> None:
    """What docs/FORMAT.md promises: no multinet code is needed to read a run."""
    path = _write(tmp_path / "p.h5", 20, encoding="jpeg")
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "multinet-run" and f.attrs["format_version"] == 1
        assert f["camera"].attrs["encoding"] == "jpeg"
        off = f["camera/right_offsets"][...]
        assert off.shape == (21,) and off[0] == 0 and off[-1] == f["camera/right"].shape[0]
        img = decode_jpeg(f["camera/right"][off[4] : off[5]].tobytes())
        assert _close_to(img, known_frame(4, 1), 4)
        assert f["control/steer"].dtype == np.float32 and f["camera/timestamp"].dtype == np.float64
        assert json.loads(f["mode/behavioral"].attrs["names"]) == ["direct", "follow", "furtive"]
        for key in ("camera/timestamp", "control/steer", "control/motor", "mode/behavioral"):
            assert f[key].attrs["units"], key  # every dataset says its unit


def test_raw_frames_are_chunked_one_frame_per_chunk(make_run) -> None:
    with h5py.File(make_run(n=4), "r") as f:
        assert f["camera/left"].chunks == (1, 94, 168, 3)
        assert f["camera/left"].compression == "lzf"


@pytest.mark.skipif(shutil.which("h5dump") is None, reason="h5dump is not installed")
def test_h5dump_reads_the_layout(make_run) -> None:
    out = subprocess.run(["h5dump", "-H", str(make_run(n=3))], capture_output=True, text=True,
                         check=True).stdout
    for name in ("camera", "left", "right", "timestamp", "steer", "motor", "behavioral",
                 "operation", "format_version", "units"):
        assert name in out, name


def test_file_appears_only_on_clean_close(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    w = RunWriter(path, block=4)
    for i in range(10):
        w.append(known_frame(i, 0), known_frame(i, 1), timestamp=i, steer=0.5, motor=0.5,
                 behavioral=0)
    assert not path.exists()
    partial = [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert len(partial) == 1 and partial[0].suffix == ".partial"
    assert list_runs(tmp_path) == []  # a reader listing runs meanwhile does not see it
    assert w.close() == path and path.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["r.h5"]


def test_error_inside_the_writer_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    with pytest.raises(RuntimeError, match="boom"):
        with RunWriter(path) as w:
            w.append(known_frame(0, 0), known_frame(0, 1), timestamp=0, steer=0.5, motor=0.5,
                     behavioral=0)
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_bad_attribute_leaves_no_partial_file(tmp_path: Path) -> None:
    with pytest.raises(TypeError):
        RunWriter(tmp_path / "r.h5", attrs={"car": object()})
    assert list(tmp_path.iterdir()) == []


def test_runs_are_never_overwritten(make_run) -> None:
    path = make_run(n=2)
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="never overwritten"):
        RunWriter(path)
    assert path.read_bytes() == before


def test_empty_run_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least one frame"):
        RunWriter(tmp_path / "r.h5").close()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "change, message",
    [
        ({"left": np.zeros((94, 168), np.uint8)}, "left frame must be uint8"),
        ({"right": np.zeros((94, 168, 3), np.float32)}, "right frame must be uint8"),
        ({"timestamp": 0.0}, "timestamps must increase"),
        ({"steer": 1.5}, r"steer must be in \[0, 1\]"),
        ({"motor": -0.1}, r"motor must be in \[0, 1\]"),
        ({"behavioral": 3}, "mode out of range"),
        ({"operation": 7}, "mode out of range"),
    ],
)
def test_append_refuses_bad_frames(tmp_path: Path, change: dict, message: str) -> None:
    frame = {"left": known_frame(0, 0), "right": known_frame(0, 1), "timestamp": 1.0,
             "steer": 0.5, "motor": 0.5, "behavioral": 0, "operation": 0}
    w = RunWriter(tmp_path / "r.h5")
    try:
        w.append(**{**frame, "timestamp": 0.0})
        with pytest.raises(ValueError, match=message):
            w.append(**{**frame, **change})
    finally:
        w.abort()


def test_extra_datasets_and_attributes(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    with RunWriter(path, attrs={"car": {"wheelbase_m": 0.33}}) as w:
        w.append(known_frame(0, 0), known_frame(0, 1), timestamp=0, steer=0.5, motor=0.5,
                 behavioral=0)
        w.add_dataset("world/path", np.arange(6.0).reshape(3, 2), attrs={"units": "metres"})
        w.set_attrs(camera={"fov_deg": 90})
    with Run(path) as run:
        assert run.attrs["car"] == {"wheelbase_m": 0.33} and run.attrs["camera"] == {"fov_deg": 90}
        np.testing.assert_array_equal(run.dataset("world/path"), np.arange(6.0).reshape(3, 2))
        assert run.dataset_attrs("world/path") == {"units": "metres"}
        assert run.dataset("sensors/gps") is None and run.dataset_attrs("sensors/gps") == {}


def test_deterministic_identity_gives_identical_bytes(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.h5", 5, run_id="abc", created="2026-01-01T00:00:00+00:00")
    b = _write(tmp_path / "b.h5", 5, run_id="abc", created="2026-01-01T00:00:00+00:00")
    assert a.read_bytes() == b.read_bytes()


def test_not_a_run(tmp_path: Path) -> None:
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    with pytest.raises(RunFormatError, match="not a readable HDF5 file"):
        Run(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(RunFormatError, match="not a multinet run"):
        Run(other)


def test_missing_layout_is_a_format_error(make_run) -> None:
    path = make_run(n=3)
    with h5py.File(path, "r+") as f:
        del f["camera/timestamp"]
    with pytest.raises(RunFormatError, match="multinet-view validate"):
        Run(path)


def test_future_version_is_refused(make_run) -> None:
    path = make_run(n=3)
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = 2
    with pytest.raises(RunFormatError, match="format version 2, this multinet-view reads 1"):
        Run(path)


def _read_in_child(run: Run, queue: multiprocessing.Queue) -> None:
    queue.put(int(run.frame(3)[0, 0, 0]))


def test_run_reopens_after_fork(make_run) -> None:
    """DataLoader workers get a forked Run; the HDF5 handle must not be shared."""
    run = Run(make_run(n=5))
    run.frame(0)  # the parent has an open handle
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_read_in_child, args=(run, queue))
    child.start()
    child.join(10)
    assert child.exitcode == 0 and queue.get(timeout=1) == known_frame(3, 0)[0, 0, 0]
    run.close()


def test_summary(make_run) -> None:
    op = np.array([0] * 30 + [1] * 20 + [2] * 10)
    b = np.array([0] * 15 + [2] * 45)
    with Run(make_run(n=60, behavioral=b, operation=op)) as run:
        s = run.summary()
    assert s.frames == 60 and s.duration_s == pytest.approx(2.0)
    assert s.mode_seconds == pytest.approx({"direct": 0.5, "follow": 0.0, "furtive": 1.5})
    assert [(c.start, c.stop) for c in s.corrections] == [(50, 60)]
    assert s.autonomy == pytest.approx((1 - 10 / 30) * 100)


def test_list_runs_skips_partial_and_other_files(tmp_path: Path, make_run) -> None:
    make_run(n=2, name="b.h5")
    (tmp_path / "sub").mkdir()
    make_run(n=2, name="a.h5", folder=tmp_path / "sub")
    (tmp_path / ".c.h5").write_bytes(b"")
    (tmp_path / "b.labels.json").write_text("{}")
    assert list_runs(tmp_path) == [tmp_path / "b.h5", tmp_path / "sub" / "a.h5"]


def test_jpeg_helpers_round_trip() -> None:
    img = known_frame(9, 1)
    data = encode_jpeg(img, quality=95)
    assert isinstance(data, bytes)
    assert _close_to(decode_jpeg(data), img, 3)
    assert _close_to(decode_jpeg(np.frombuffer(data, np.uint8)), img, 3)
