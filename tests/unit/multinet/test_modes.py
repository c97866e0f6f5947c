"""Modes, segments and autonomy, checked against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.modes import (
    BEHAVIORAL_NAMES,
    OPERATION_NAMES,
    BehavioralMode,
    OperationMode,
    Segment,
    autonomy_percent,
    correction_segments,
    frame_durations,
    from_segments,
    parse_behavioral,
    to_segments,
)


def test_names_follow_the_paper() -> None:
    assert BEHAVIORAL_NAMES == ("direct", "follow", "furtive")
    assert OPERATION_NAMES == ("expert", "autonomous", "correctional")
    assert BehavioralMode.FURTIVE == 2 and OperationMode.CORRECTIONAL == 2


@pytest.mark.parametrize("name, mode", [("direct", 0), (" Follow ", 1), ("FURTIVE", 2)])
def test_parse_behavioral(name: str, mode: int) -> None:
    assert parse_behavioral(name) == mode


def test_parse_behavioral_names_the_choices() -> None:
    with pytest.raises(ValueError, match="unknown behavioral mode 'sideways'; choose one of "
                                         "direct, follow, furtive"):
        parse_behavioral("sideways")


def test_to_segments() -> None:
    segs = to_segments(np.array([0, 0, 2, 2, 2, 1, 0, 0]))
    assert segs == [Segment(0, 2, 0), Segment(2, 5, 2), Segment(5, 6, 1), Segment(6, 8, 0)]
    assert [s.length for s in segs] == [2, 3, 1, 2]
    assert to_segments(np.array([], np.uint8)) == []
    assert to_segments(np.array([1])) == [Segment(0, 1, 1)]


def test_segments_round_trip() -> None:
    values = np.random.default_rng(3).integers(0, 3, 200).astype(np.uint8)
    out = from_segments(to_segments(values), 200)
    np.testing.assert_array_equal(out, values)
    assert out.dtype == np.uint8


def test_from_segments_fills_and_clips() -> None:
    out = from_segments([Segment(-3, 2, 1), Segment(4, 99, 2)], 6, fill=0)
    np.testing.assert_array_equal(out, [1, 1, 0, 0, 2, 2])


def test_frame_durations() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3, 2.0, 2.1])  # a 1.7 s pause after 0.3 s
    np.testing.assert_allclose(frame_durations(t), [0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    # the last frame stands for the median period
    np.testing.assert_allclose(frame_durations(np.array([0.0, 0.05, 0.15])), [0.05, 0.1, 0.075])
    np.testing.assert_allclose(frame_durations(np.array([5.0])), [1 / 30])
    assert frame_durations(np.array([])).size == 0


def test_correction_segments() -> None:
    op = np.array([1, 2, 2, 1, 1, 2, 0])
    assert correction_segments(op) == [Segment(1, 3, 2), Segment(5, 6, 2)]
    assert correction_segments(np.zeros(5)) == []


def test_autonomy_percent_by_the_papers_formula() -> None:
    t = np.arange(10) * 0.1
    # 2 expert frames (not part of the trial), 6 autonomous, 2 correctional
    op = np.array([0, 0, 1, 1, 2, 2, 1, 1, 1, 1])
    assert autonomy_percent(op, t) == pytest.approx((1 - 0.2 / 0.8) * 100)  # 75 %


def test_autonomy_weighs_frames_by_their_time() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.25, 0.3, 0.4])  # frame 2 and 3 last 0.05 s each
    op = np.array([1, 1, 2, 2, 1, 1])
    assert autonomy_percent(op, t) == pytest.approx((1 - 0.1 / 0.5) * 100)


def test_autonomy_is_undefined_for_expert_driving() -> None:
    assert autonomy_percent(np.zeros(5), np.arange(5) / 30) is None
    assert autonomy_percent(np.ones(5), np.arange(5) / 30) == pytest.approx(100.0)
    assert autonomy_percent(np.full(5, 2), np.arange(5) / 30) == pytest.approx(0.0)
