"""Correct next: the moments of a run worth a person's look first, ranked.

Two signals say where a model is unsure or wrong, and both come from the one prediction path
(`multinet.predict`), never recomputed here:

- **disagreement** between two models (MultiNet and MTL, or two trials): `pair_disagreement`,
  the mean squared difference of their 20 outputs, on the moments both can be scored on. Where
  two networks trained on the same data disagree, at least one of them is wrong; it needs no
  ground truth, so it ranks autonomous drives as well as expert runs.
- **error** of one model where ground truth exists: `RunPrediction.error`, the paper's
  validation error of the moment (the squared error of the 10th steer and motor).

A queue lists each bad stretch once: its peak, with no other entry within `APART` frames
(`spread_rank`, as Compare's worst moments). Moments a person marked reviewed (the labels
sidecar's review marks) leave the queue; the peaks are found before they are removed, so a
reviewed peak's neighbours do not take its place.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from multinet.moments import Split
from multinet.predict import APART, RunPrediction, finite_or_none, pair_disagreement, spread_rank

Rank = Literal["disagreement", "error"]
RANKS: tuple[str, ...] = get_args(Rank)


class QueueError(ValueError):
    """The queue cannot be made as asked (one model given for disagreement, say)."""


@dataclass(frozen=True)
class QueueEntry:
    """One moment to look at: its frame, the score it is ranked by, and both signals."""

    frame: int
    score: float
    disagreement: float | None  # between the first two models; None with one model
    errors: dict[str, float | None]  # per model: the moment's error; None: no ground truth


@dataclass(frozen=True)
class ReviewQueue:
    by: Rank
    models: tuple[str, ...]
    entries: list[QueueEntry]  # ranked, reviewed moments left out
    reviewed: int  # peaks left out because a person reviewed them


def rank_scores(predictions: Mapping[str, RunPrediction], by: Rank,
                split: Split) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The frames that can be ranked, the score per frame (N,), and the disagreement (or None)."""
    if by not in RANKS:
        raise QueueError(f"rank by {by!r}: choose {' or '.join(RANKS)}")
    if not predictions:
        raise QueueError("name at least one model")
    order = list(predictions)
    both = None
    if len(order) >= 2:
        frames, both = pair_disagreement(predictions[order[0]], predictions[order[1]], split)
    if by == "disagreement":
        if both is None:
            raise QueueError("ranking by disagreement needs two models (MultiNet and MTL, say)")
        return frames, both, both
    first = predictions[order[0]]
    return first.moments[split], first.error, both


def review_queue(predictions: Mapping[str, RunPrediction], by: Rank = "disagreement",
                 split: Split = "all", reviewed: np.ndarray | None = None,
                 apart: int = APART) -> ReviewQueue:
    """The run's moments ranked by `by`, highest first, each stretch once, reviewed ones out.

    `predictions`: model -> its RunPrediction of the run (the first two are compared);
    `reviewed`: (N,) bool, True where a person marked the moment reviewed.
    """
    frames, score, both = rank_scores(predictions, by, split)
    peaks = spread_rank(score, frames, apart)
    done = np.zeros(len(score), bool) if reviewed is None else np.asarray(reviewed, bool)
    entries = []
    for frame, value in peaks:
        if done[frame]:
            continue
        entries.append(QueueEntry(
            frame, value,
            None if both is None else finite_or_none(float(both[frame])),
            {m: finite_or_none(float(p.error[frame])) for m, p in predictions.items()}))
    return ReviewQueue(by, tuple(predictions), entries, len(peaks) - len(entries))


__all__ = ["RANKS", "QueueEntry", "QueueError", "Rank", "ReviewQueue", "rank_scores",
           "review_queue"]
