"""Which moments train and which validate, and in what mix they are drawn.

Two ideas from the paper and from hard experience:

- **Split by contiguous segment, never by random frame.** Frames 33 ms apart are nearly identical,
  so a random-frame split puts near-copies of every validation moment into training and the
  validation loss says nothing. Each run is cut into segments of about `segment_frames` frames;
  a deterministic hash of (run_id, segment, seed) picks which segments validate. The choice
  depends on the run alone, so adding runs (DAgger) never moves an old frame across the split.
- **Mode-equalized batches.** The paper trains MultiNet on batches with an equal share of each
  behavioral mode, so a rare mode (furtive) is not drowned by a common one (direct).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator

import numpy as np
import torch.utils.data


def segment_bounds(n_frames: int, segment_frames: int) -> np.ndarray:
    """Boundaries of a run's split segments: (n_seg + 1,) int64, from 0 to n_frames.

    n_seg = n_frames // segment_frames (at least 1), spread evenly, so every segment has
    between segment_frames and 2 * segment_frames - 1 frames and no tail is a sliver whose
    moments would all be lost at its boundary.
    """
    n_seg = max(1, n_frames // max(1, segment_frames))
    return np.linspace(0, n_frames, n_seg + 1).round().astype(np.int64)


def _segment_key(run_id: str, segment: int, seed: int) -> int:
    digest = hashlib.sha256(f"{run_id}/{segment}/{seed}".encode()).digest()
    return int.from_bytes(digest[:8], "big")


def validation_segments(run_id: str, n_segments: int, val_fraction: float, seed: int) -> np.ndarray:
    """(n_segments,) bool, True where the segment belongs to validation.

    The round(val_fraction * n_segments) segments with the smallest hash validate; at least one
    when the run has two or more segments (and val_fraction > 0), at most all but one, so every
    run contributes to both sides. A run with one segment trains only.
    """
    out = np.zeros(n_segments, dtype=bool)
    if n_segments < 2 or val_fraction <= 0:
        return out
    n_val = min(n_segments - 1, max(1, round(val_fraction * n_segments)))
    keys = [_segment_key(run_id, j, seed) for j in range(n_segments)]
    out[np.argsort(keys, kind="stable")[:n_val]] = True
    return out


def validation_frames(
    run_id: str, n_frames: int, *, segment_frames: int, val_fraction: float, seed: int
) -> np.ndarray:
    """(n_frames,) bool, True where the frame lies in a validation segment."""
    bounds = segment_bounds(n_frames, segment_frames)
    chosen = validation_segments(run_id, len(bounds) - 1, val_fraction, seed)
    return np.repeat(chosen, np.diff(bounds))


class ModeBalancedBatchSampler(torch.utils.data.Sampler[list[int]]):
    """Batches with an equal share of every behavioral mode present, as the paper trains.

    Each mode draws from its own shuffled stream of moments, reshuffled when used up, so a rare
    mode repeats within an epoch and a common one is subsampled (a different subset each epoch).
    When batch_size is not a multiple of the number of modes, the extra places rotate among the
    modes. An epoch has len(modes) // (batch_size * num_replicas) batches per replica (rounded up
    when drop_last is False, and at least one); every batch is full. With DDP give each rank its
    `rank` and the same seed, and call set_epoch(epoch) on all of them: the ranks share one
    arrangement and take disjoint batches of it.

    Args:
        modes: (N,) behavioral mode index of every moment (MomentDataset.behavioral).
        batch_size: moments per batch on one replica.
    """

    def __init__(
        self,
        modes: np.ndarray,
        batch_size: int,
        *,
        seed: int = 0,
        num_replicas: int = 1,
        rank: int = 0,
        drop_last: bool = True,
    ) -> None:
        modes = np.asarray(modes)
        if modes.ndim != 1 or modes.size == 0:
            raise ValueError(f"modes must be a non-empty 1-D array, got shape {modes.shape}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        if num_replicas < 1 or not 0 <= rank < num_replicas:
            raise ValueError(f"rank must be in 0..num_replicas-1, got {rank} of {num_replicas}")
        self.batch_size, self.seed, self.drop_last = batch_size, seed, drop_last
        self.num_replicas, self.rank = num_replicas, rank
        self.epoch = 0
        self.present = np.unique(modes)  # the modes that have moments, ascending
        self._members = [np.flatnonzero(modes == m) for m in self.present]
        self._n = modes.size

    def set_epoch(self, epoch: int) -> None:
        """A different, reproducible arrangement per epoch (and the same on every DDP rank)."""
        self.epoch = epoch

    def __len__(self) -> int:
        per_step = self.batch_size * self.num_replicas
        n = self._n // per_step if self.drop_last else math.ceil(self._n / per_step)
        return max(1, n)

    def _quotas(self, n_batches: int, rng: np.random.Generator) -> np.ndarray:
        """(n_batches, n_modes) moments per mode per batch; each row sums to batch_size."""
        k = len(self.present)
        base, extra = divmod(self.batch_size, k)
        quotas = np.full((n_batches, k), base, dtype=np.int64)
        if extra:
            order = rng.permutation(k)
            for b in range(n_batches):  # the extra places rotate, so modes get them equally often
                quotas[b, order[(b * extra + np.arange(extra)) % k]] += 1
        return quotas

    def _stream(self, members: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
        """`count` indices drawn from `members` by shuffled passes (no repeat within a pass)."""
        passes = math.ceil(count / members.size)
        return np.concatenate([rng.permutation(members) for _ in range(passes)])[:count]

    def __iter__(self) -> Iterator[list[int]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        n_global = len(self) * self.num_replicas
        quotas = self._quotas(n_global, rng)  # (n_global, k)
        ends = np.cumsum(quotas, axis=0)  # (n_global, k) end of each batch's take per stream
        streams = [self._stream(m, int(ends[-1, j]), rng) for j, m in enumerate(self._members)]
        for b in range(self.rank, n_global, self.num_replicas):
            parts = [s[ends[b, j] - quotas[b, j] : ends[b, j]] for j, s in enumerate(streams)]
            # mixed order within the batch, from its own generator: the same on every rank
            order = np.random.default_rng([self.seed, self.epoch, b]).permutation(self.batch_size)
            yield np.concatenate(parts)[order].tolist()


__all__ = [
    "ModeBalancedBatchSampler",
    "segment_bounds",
    "validation_frames",
    "validation_segments",
]
