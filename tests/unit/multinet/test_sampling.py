"""The train/validation split by segment and the mode-equalized batch sampler."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from multinet.moments import MomentConfig, MomentDataset
from multinet.sampling import ModeBalancedBatchSampler, segment_bounds, validation_segments


def window(t: int, stride: int = 1) -> range:
    """Frames moment t needs: t-1 .. t + 10 * stride."""
    return range(t - 1, t + 10 * stride + 1)


@pytest.mark.parametrize("stride", [1, 3])
def test_no_frame_serves_both_sides_and_segments_are_whole(make_run, stride: int) -> None:
    runs = [make_run(n=600, name="a.h5"), make_run(n=430, name="b.h5")]
    config = MomentConfig(stride=stride, segment_frames=50, val_fraction=0.2)
    train = MomentDataset(runs, config, split="train")
    val = MomentDataset(runs, config, split="val")
    for r in range(2):
        used = [
            {f for t in ds.frame_index[ds.run_index == r] for f in window(int(t), stride)}
            for ds in (train, val)
        ]
        assert used[0] and used[1] and not used[0] & used[1]
        # every segment lies wholly on one side
        bounds = segment_bounds(600 if r == 0 else 430, 50)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            frames = set(range(a, b))
            assert not (frames & used[0] and frames & used[1])
    assert set(train.run_ids) == set(val.run_ids)


def test_split_is_deterministic_aims_at_the_fraction_and_follows_the_seed(make_run) -> None:
    path = make_run(n=2000)
    config = MomentConfig(segment_frames=100, val_fraction=0.1)
    val = MomentDataset([path], config, split="val")
    again = MomentDataset([path], config, split="val")
    assert val.frame_index.tolist() == again.frame_index.tolist()
    segments = set((val.frame_index // 100).tolist())
    assert len(segments) == 2  # 10% of 20 segments
    # another seed picks other segments (run ids are random, so any one seed may pick the same
    # 2 of 20 by chance, 1 in 190: three seeds all doing so would be a broken seed)
    reseeded = [
        set((MomentDataset([path], MomentConfig(segment_frames=100, split_seed=k), split="val")
             .frame_index // 100).tolist())
        for k in (1, 2, 3)
    ]
    assert any(r != segments for r in reseeded)
    everything = MomentDataset([path], config)
    train = MomentDataset([path], config, split="train")
    assert len(train) + len(val) < len(everything)  # moments across a boundary are dropped


def test_short_runs_train_only_and_two_segments_give_one_to_validation() -> None:
    assert not validation_segments("r", 1, 0.1, 0).any()
    two = validation_segments("r", 2, 0.1, 0)
    assert two.sum() == 1
    assert validation_segments("r", 10, 0.0, 0).sum() == 0
    assert validation_segments("r", 3, 0.9, 0).sum() == 2  # never all: the run also trains
    bounds = segment_bounds(1050, 300)
    assert bounds.tolist() == [0, 350, 700, 1050]  # no sliver of a tail segment
    assert segment_bounds(100, 300).tolist() == [0, 100]


def test_adding_a_run_does_not_move_the_split_of_the_others(make_run) -> None:
    a, b = make_run(n=600, name="a.h5"), make_run(n=600, name="b.h5")
    config = MomentConfig(segment_frames=100)
    alone = MomentDataset([a], config, split="val").frame_index
    both = MomentDataset([a, b], config, split="val")
    assert both.frame_index[both.run_index == 0].tolist() == alone.tolist()


def test_batches_hold_an_equal_share_of_each_mode() -> None:
    modes = np.array([0] * 700 + [1] * 200 + [2] * 100)  # furtive is rare
    sampler = ModeBalancedBatchSampler(modes, 30, seed=0)
    batches = list(sampler)
    assert len(batches) == len(sampler) == 1000 // 30
    for batch in batches:
        assert len(batch) == 30
        assert Counter(modes[batch].tolist()) == {0: 10, 1: 10, 2: 10}
    rare = [i for batch in batches for i in batch if modes[i] == 2]
    assert set(rare) == set(range(900, 1000))  # a rare mode repeats, all of it is seen


def test_remainders_rotate_and_missing_modes_share_the_batch() -> None:
    modes = np.array([0] * 50 + [1] * 50 + [2] * 50)
    batches = list(ModeBalancedBatchSampler(modes, 10, drop_last=False))
    assert len(batches) == 15
    per_mode = Counter(modes[i] for b in batches for i in b)
    assert max(per_mode.values()) - min(per_mode.values()) <= 1  # 3, 3, 3 + one extra each
    two = np.array([0] * 40 + [2] * 10)
    for batch in ModeBalancedBatchSampler(two, 8):
        assert Counter(two[batch].tolist()) == {0: 4, 2: 4}


def test_epochs_are_reproducible_and_differ() -> None:
    modes = np.arange(300) % 3
    s = ModeBalancedBatchSampler(modes, 12, seed=5)
    first = list(s)
    assert list(ModeBalancedBatchSampler(modes, 12, seed=5)) == first
    s.set_epoch(1)
    assert list(s) != first
    assert sum(len(b) for b in first) == len(set(i for b in first for i in b)) == 300


def test_ddp_ranks_get_disjoint_batches_of_one_arrangement() -> None:
    modes = np.arange(600) % 3
    ranks = [ModeBalancedBatchSampler(modes, 12, seed=2, num_replicas=3, rank=r) for r in range(3)]
    for s in ranks:
        s.set_epoch(4)
    got = [list(s) for s in ranks]
    assert {len(g) for g in got} == {600 // 36}
    seen = [i for g in got for b in g for i in b]
    assert len(seen) == len(set(seen)) == 576  # one pass over the moments, split among ranks
    for g in got:
        assert all(Counter(modes[b].tolist()) == {0: 4, 1: 4, 2: 4} for b in g)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"modes": np.array([]), "batch_size": 4}, "non-empty"),
     ({"modes": np.zeros(10), "batch_size": 0}, "batch_size"),
     ({"modes": np.zeros(10), "batch_size": 2, "rank": 2, "num_replicas": 2}, "rank")],
)
def test_sampler_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ModeBalancedBatchSampler(**kwargs)
