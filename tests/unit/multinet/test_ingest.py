"""Ingest: asynchronous streams -> one run, against values worked out by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multinet.ingest import (
    FrameStream,
    IngestError,
    ModeStream,
    SignalStream,
    fit_frame,
    ingest,
    synchronize,
)
from multinet.runs import Run
from multinet.validate import validate
from tests.conftest import known_frame


def _frames(t: list[float] | np.ndarray, camera: int = 0, first: int = 0) -> FrameStream:
    """Frame i is known_frame(first + i, camera), so a test can tell which one was written."""
    return FrameStream(np.asarray(t, float), lambda i: known_frame(first + i, camera))


def _signal(t: list[float] | np.ndarray, v: list[float] | np.ndarray) -> SignalStream:
    return SignalStream(np.asarray(t, float), np.asarray(v, float))


def _const(t: list[float] | np.ndarray, value: float = 0.5) -> SignalStream:
    return _signal(t, np.full(len(t), value))


def _which(img: np.ndarray) -> int:
    """The frame number known_frame drew into img (raw frames: exact)."""
    camera = 0 if img[0, 0, 1] < 120 else 1
    return next(i for i in range(256) if (img == known_frame(i, camera)).all())


LEFT = [0.0, 0.1, 0.2, 0.3, 0.4]


def test_signals_interpolated_right_matched_modes_held(tmp_path: Path) -> None:
    report = ingest(
        tmp_path / "r.h5",
        left=_frames(LEFT),
        # right frames j = 0..5; nearest to the left times: 0, 2, 3, 4, 5 (j=1 at 0.06 loses)
        right=_frames([0.01, 0.06, 0.08, 0.21, 0.29, 0.43], camera=1, first=10),
        # steer halfway between samples 0.1 s apart: the mean of each pair
        steer=_signal([-0.05, 0.05, 0.15, 0.25, 0.35, 0.45], [0, 0.2, 0.4, 0.6, 0.8, 1.0]),
        # motor at 2.5 Hz, slower than the camera: interpolated between its samples, not dropped
        motor=_signal([0.0, 0.4], [0.5, 0.9]),
        behavioral=ModeStream(np.array([0.15, 0.32]), np.array([2, 1])),
        operation=ModeStream(np.array([-1.0, 0.25]), np.array([1, 2])),
        encoding="raw",
        source="hand",
    )
    assert (report.frames, report.dropped, report.gaps) == (5, 0, [])
    with Run(report.path) as run:
        np.testing.assert_array_equal(run.timestamps, LEFT)
        np.testing.assert_allclose(run.steer, [0.1, 0.3, 0.5, 0.7, 0.9], atol=1e-6)
        np.testing.assert_allclose(run.motor, [0.5, 0.6, 0.7, 0.8, 0.9], atol=1e-6)
        # held, never interpolated: 0 before the first switch at 0.15 s, 2 until 0.32 s, then 1
        np.testing.assert_array_equal(run.behavioral, [0, 0, 2, 2, 1])
        np.testing.assert_array_equal(run.operation, [1, 1, 1, 2, 2])
        assert [_which(run.frame(i, "left")) for i in range(5)] == [0, 1, 2, 3, 4]
        assert [_which(run.frame(i, "right")) for i in range(5)] == [10, 12, 13, 14, 15]
        assert run.attrs["stereo"] is True and run.attrs["source"] == "hand"
        assert run.frame_rate == pytest.approx(10.0)
        assert run.attrs["ingest"]["modes"] == "held from the last value"
    assert validate(report.path) == []
    assert any("right: matched by nearest timestamp" in n for n in report.notes)


def test_gap_is_reported_and_never_interpolated_across(tmp_path: Path) -> None:
    left = [0.0, 0.1, 0.2, 0.3, 1.0, 1.1, 1.2]  # the camera paused for 0.7 s
    steer_t = [-0.05, 0.05, 0.15, 0.25, 0.35, 1.05, 1.15, 1.25]
    report = ingest(
        tmp_path / "r.h5", left=_frames(left), encoding="raw",
        steer=_signal(steer_t, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]), motor=_const(left),
    )
    assert report.gaps == [(0.3, 1.0)]
    # the frame at 1.0 s lies between steer samples 0.35 and 1.05: 0.65 s apart, far beyond the
    # 0.2 s tolerance (2 periods), so it is dropped rather than given an invented steer
    assert report.frames == 6 and report.dropped == 1
    assert report.dropped_by == {"no steer sample within 0.200 s on both sides": 1}
    assert any("left: gap from 0.300 s to 1.000 s" in n for n in report.notes)
    with Run(report.path) as run:
        np.testing.assert_array_equal(run.timestamps, [0.0, 0.1, 0.2, 0.3, 1.1, 1.2])
        np.testing.assert_allclose(run.steer, [0.05, 0.15, 0.25, 0.35, 0.55, 0.65], atol=1e-6)
        assert run.attrs["ingest"]["gaps"] == [[0.3, 1.0]]
        assert run.attrs["ingest"]["dropped"] == 1


def test_hole_in_a_signal_drops_the_frames_inside_it() -> None:
    t = np.arange(12) * 0.1
    steer_t = np.delete(t, [5, 6, 7])  # no steer from 0.4 s to 0.8 s
    plan = synchronize(t, None, _const(steer_t), _const(t))
    np.testing.assert_allclose(plan.timestamps, np.delete(t, [5, 6, 7]))
    assert plan.dropped == 3 and plan.gaps == []  # the camera had no gap
    assert any("steer: no samples from 0.400 s to 0.800 s" in n for n in plan.notes)


def test_synchronize_reads_no_frames() -> None:
    """Planning works on timestamps alone, so a bag's frames are read once, while writing."""
    plan = synchronize(np.array(LEFT), np.array(LEFT) + 0.001, _const(LEFT), _const(LEFT))
    np.testing.assert_array_equal(plan.right, [0, 1, 2, 3, 4])
    assert plan.period_s == pytest.approx(0.1)


def test_right_frame_too_far_away_drops_the_pair() -> None:
    plan = synchronize(np.array(LEFT), np.array([0.0, 0.1, 0.35, 0.4]), _const(LEFT), _const(LEFT))
    # at 0.2 s the nearest right frame is 0.1 s away: still within one period, kept;
    # at 0.3 s it is 0.05 s away; everything is kept, and 0.2 matches the earlier one on a tie
    np.testing.assert_array_equal(plan.right, [0, 1, 1, 2, 3])
    far = synchronize(np.array(LEFT), np.array([0.0, 0.1, 0.4, 0.5]), _const(LEFT), _const(LEFT),
                      gap_factor=1.5)  # tolerance 0.075 s: at 0.2 and 0.3 s the nearest is 0.1 off
    np.testing.assert_allclose(far.timestamps, [0.0, 0.1, 0.4])
    assert far.dropped_by == {"no right frame within 0.075 s": 2}


def test_mono_camera_fills_both_sides(tmp_path: Path) -> None:
    report = ingest(tmp_path / "m.h5", left=_frames(LEFT), steer=_const(LEFT), motor=_const(LEFT),
                    encoding="raw")
    with Run(report.path) as run:
        for i in range(5):
            np.testing.assert_array_equal(run.frame(i, "left"), run.frame(i, "right"))
        assert run.attrs["stereo"] is False
        assert run.attrs["ingest"]["right"] == "mono: left fills both sides"
    assert "mono camera: the left frame fills both sides" in report.notes


def test_default_modes_and_jpeg_by_default(tmp_path: Path) -> None:
    calls: list[tuple[int, int]] = []
    report = ingest(tmp_path / "d.h5", left=_frames(LEFT), steer=_const(LEFT), motor=_const(LEFT),
                    default_behavioral=2, default_operation=1,
                    progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 5), (2, 5), (3, 5), (4, 5), (5, 5)]
    with Run(report.path) as run:
        assert run.encoding == "jpeg"
        np.testing.assert_array_equal(run.behavioral, [2] * 5)
        np.testing.assert_array_equal(run.operation, [1] * 5)
    assert validate(report.path) == []


def test_other_sizes_are_centre_cropped_then_resized(tmp_path: Path) -> None:
    """A DonkeyCar 120x160 frame: top and bottom 15 rows go, the 90x160 middle is scaled."""
    img = np.zeros((120, 160, 3), np.uint8)
    img[:15] = (255, 0, 0)
    img[15:105] = (0, 200, 0)
    img[105:] = (0, 0, 255)
    stream = FrameStream(np.array(LEFT), lambda i: img)
    report = ingest(tmp_path / "c.h5", left=stream, steer=_const(LEFT), motor=_const(LEFT),
                    encoding="raw")
    with Run(report.path) as run:
        frame = run.frame(0)
        assert frame.shape == (94, 168, 3)
        np.testing.assert_array_equal(frame, np.broadcast_to([0, 200, 0], (94, 168, 3)))
        resize = run.attrs["ingest"]["resize"]["left"]
        assert resize["from"] == [120, 160] and resize["crop"] == [15, 0, 90, 160]
        assert resize["scale"] == pytest.approx(94 / 90)
    assert any("fitted to 94x168" in n for n in report.notes)


def test_fit_frame_trims_the_sides_of_a_wide_frame() -> None:
    img = np.zeros((94, 300, 3), np.uint8)
    img[:, 66:234] = 90
    out, crop = fit_frame(img, (94, 168))
    assert crop == (0, 66, 94, 168)
    np.testing.assert_array_equal(out, np.full((94, 168, 3), 90, np.uint8))
    same = known_frame(1, 0)
    assert fit_frame(same, (94, 168))[0] is same  # the right size is left alone


def test_duplicates_unsorted_and_nan_samples(tmp_path: Path) -> None:
    left = _frames([0.0, 0.1, 0.1, 0.2, 0.3])  # frames 1 and 2 share a timestamp
    steer = _signal([0.3, 0.0, 0.2, 0.1, 0.15], [0.6, 0.0, 0.4, 0.2, np.nan])  # out of order
    report = ingest(tmp_path / "u.h5", left=left, steer=steer, motor=_const([0, 0.3]),
                    encoding="raw")
    assert report.frames == 4 and report.dropped == 1
    assert report.dropped_by == {"duplicate left timestamp": 1}
    assert "steer: timestamps were out of order; sorted" in report.notes
    assert "steer: 1 NaN samples ignored" in report.notes
    with Run(report.path) as run:
        np.testing.assert_allclose(run.steer, [0.0, 0.2, 0.4, 0.6], atol=1e-6)
        assert [_which(run.frame(i)) for i in range(4)] == [0, 1, 3, 4]  # the first of a tie


def test_datasets_and_attributes_are_stored(tmp_path: Path) -> None:
    gps = np.array([[0.0, 52.1, 4.3], [0.4, 52.2, 4.4]])
    report = ingest(tmp_path / "g.h5", left=_frames(LEFT), steer=_const(LEFT), motor=_const(LEFT),
                    attrs={"car": {"wheelbase_m": 0.26}}, datasets={"sensors/gps": gps},
                    source="donkeycar tub")
    with Run(report.path) as run:
        np.testing.assert_array_equal(run.dataset("sensors/gps"), gps)
        assert run.attrs["car"] == {"wheelbase_m": 0.26} and run.attrs["source"] == "donkeycar tub"


def _assert_nothing_written(folder: Path) -> None:
    assert list(folder.iterdir()) == [], "a failed ingest must leave no file, partial or final"


def test_a_failing_frame_reader_leaves_nothing(tmp_path: Path) -> None:
    def get(i: int) -> np.ndarray:
        if i == 3:
            raise OSError("bad block in the bag")
        return known_frame(i, 0)

    out = tmp_path / "runs"
    out.mkdir()
    with pytest.raises(IngestError, match="left frame 3 could not be read: bad block in the bag"):
        ingest(out / "f.h5", left=FrameStream(np.array(LEFT), get), steer=_const(LEFT),
               motor=_const(LEFT))
    _assert_nothing_written(out)


def test_existing_run_is_never_overwritten(tmp_path: Path) -> None:
    out = tmp_path / "r.h5"
    out.write_bytes(b"precious")
    with pytest.raises(IngestError, match="never overwritten"):
        ingest(out, left=_frames(LEFT), steer=_const(LEFT), motor=_const(LEFT))
    assert out.read_bytes() == b"precious"


@pytest.mark.parametrize(
    "change, message",
    [
        ({"steer": _signal(LEFT, [0, 0.5, 1.5, 0.5, 0.5])},
         r"steer: value 1.5 at sample 2 is outside \[0, 1\].*map its range"),
        ({"motor": _signal(LEFT, [0.5] * 4)}, "motor: 4 values for 5 timestamps"),
        ({"steer": _const((1.7e9 + np.array(LEFT)) * 1000)}, "share one clock"),  # in ms
        ({"steer": _signal(LEFT, [np.nan] * 5)}, "steer: every value is NaN"),
        ({"behavioral": ModeStream(np.array([0.0]), np.array([3]))},
         "behavioral: mode index 3 at sample 0 is outside 0..2"),
        ({"operation": ModeStream(np.array([0.0]), np.array([0.5]))},
         "operation: mode values must be integers"),
        ({"left": _frames([0.0])}, "at least 2 frames"),
        ({"left": _frames([0.0, np.inf])}, "left: timestamp inf at sample 1 is not finite"),
        ({"left": FrameStream(np.array(LEFT), lambda i: np.zeros((94, 168), np.uint8))},
         r"left frame 0: expected an HxWx3 uint8 RGB image, got uint8 \(94, 168\)"),
        ({"right": FrameStream(np.array(LEFT), lambda i: np.zeros((94, 168, 3), np.float32))},
         "right frame 0: expected an HxWx3 uint8"),
        ({"gap_factor": 1.0}, "gap_factor must be > 1"),
        ({"default_behavioral": 5}, "default_behavioral must be in 0..2, not 5"),
        ({"attrs": {"car": object()}}, "attribute 'car': object cannot be stored"),
        ({"size": (0, 168)}, "size must be"),
    ],
)
def test_bad_streams_are_refused_and_leave_nothing(
    tmp_path: Path, change: dict, message: str
) -> None:
    streams = {"left": _frames(LEFT), "steer": _const(LEFT), "motor": _const(LEFT), **change}
    if "share one clock" in message:  # epoch seconds, as recorders write them
        streams["left"] = _frames(1.7e9 + np.array(LEFT))
        streams["motor"] = _const(1.7e9 + np.array(LEFT))
    with pytest.raises(IngestError, match=message):
        ingest(tmp_path / "bad.h5", **streams)
    _assert_nothing_written(tmp_path)


def test_edge_frame_within_one_sample_period_is_kept_with_the_edge_value() -> None:
    """The first steer sample 0.5 ms after the first frame, the last 0.5 ms before the last:
    both edge frames are kept, holding the edge sample's value (issue 14)."""
    t = np.arange(10) / 30.0
    st = np.linspace(t[0] + 0.0005, t[-1] - 0.0005, 15)
    sv = np.linspace(0.2, 0.8, 15)
    plan = synchronize(t, None, SignalStream(st, sv), _const(t))
    assert plan.dropped == 0 and plan.dropped_by == {}
    np.testing.assert_allclose(plan.timestamps, t)
    assert plan.steer[0] == pytest.approx(0.2) and plan.steer[-1] == pytest.approx(0.8)


def test_edge_frame_farther_than_one_sample_period_is_dropped() -> None:
    """Extrapolation reaches one signal period, not the whole tolerance: a signal (period
    0.02 s) that starts 0.06 s after the camera leaves the two frames before it dropped."""
    t = np.arange(10) / 30.0
    st = np.arange(0.06, t[-1] + 0.02, 0.02)
    plan = synchronize(t, None, SignalStream(st, np.full(st.size, 0.5)), _const(t))
    np.testing.assert_allclose(plan.timestamps, t[2:])  # 60 and 27 ms before the first sample
    assert plan.dropped_by == {"no steer sample within 0.067 s on both sides": 2}
