"""Excluded frames leave the data: exactly the moments touching them leave the training Dataset,
evaluation's split and DAgger's count; undo brings them back."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.dagger import correction_moments
from multinet.labels import exclude_frames, include_frames, undo_edit
from multinet.moments import MomentConfig, MomentDataset, excluded_moments
from multinet.predict import split_moments
from multinet.runs import Run

N = 400


def _touching(frames: np.ndarray, stride: int, start: int, stop: int) -> set[int]:
    """Moments whose images (t-1, t) or targets (t + k * stride) fall in [start, stop), by hand."""
    out = set()
    for t in frames.tolist():
        used = [t - 1, t] + [t + k * stride for k in range(1, 11)]
        if any(start <= f < stop for f in used):
            out.add(t)
    return out


@pytest.mark.parametrize("stride", [1, 3])
def test_an_excluded_range_removes_exactly_its_moments_and_undo_brings_them_back(
    make_run, stride: int
) -> None:
    path = make_run(n=N)
    config = MomentConfig(stride=stride, segment_frames=50)
    before = MomentDataset([path], config, split="train")
    frames = before.frame_index.copy()
    start = int(frames[len(frames) // 2])  # inside the training side
    with Run(path) as run:
        exclude_frames(run, start, start + 11, "camera covered", version=0)
    after = MomentDataset([path], config, split="train")
    gone = set(frames.tolist()) - set(after.frame_index.tolist())
    assert gone == _touching(frames, stride, start, start + 11) and gone  # exactly those
    assert set(after.frame_index.tolist()) <= set(frames.tolist())  # nothing new appears
    assert before.stale_runs() == [0]  # a Dataset built before the edit knows it is stale
    with Run(path) as run:
        undo_edit(run, version=1)
    again = MomentDataset([path], config, split="train")
    np.testing.assert_array_equal(again.frame_index, frames)
    np.testing.assert_array_equal(again.targets(np.arange(len(again))),
                                  before.targets(np.arange(len(before))))


def test_evaluation_splits_and_dagger_counts_skip_excluded_moments(make_run) -> None:
    path = make_run(n=N)
    config = MomentConfig(segment_frames=50)
    splits = split_moments(path, config)
    total = correction_moments(path, config)
    with Run(path) as run:
        exclude_frames(run, 10, 20, version=0)
        exclude_frames(run, 300, 302, version=1)
    cut = split_moments(path, config)
    for split in ("train", "val", "all"):
        expected = (set(splits[split].tolist()) - _touching(splits[split], 1, 10, 20)
                    - _touching(splits[split], 1, 300, 302))
        assert set(cut[split].tolist()) == expected
    assert correction_moments(path, config) == len(cut["all"]) < total
    with Run(path) as run:  # an inclusion over the ranges takes them back
        include_frames(run, 0, N, version=2)
    assert {k: v.tolist() for k, v in split_moments(path, config).items()} == {
        k: v.tolist() for k, v in splits.items()}


def test_excluded_moments_checks_both_images_and_every_target() -> None:
    excluded = np.zeros(40, bool)
    excluded[20] = True
    t = np.arange(1, 20)
    out = excluded_moments(t, 2, excluded)
    # frame 20 is image t-1 of t=21 (not listed), image t of none here, target k of t=20-2k
    assert t[out].tolist() == sorted(20 - 2 * k for k in range(1, 10))
