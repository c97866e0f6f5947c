"""The correct-next queue: ranked by the prediction path's disagreement and error, reviewed out."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.moments import MomentConfig
from multinet.predict import RunPrediction, disagreement, spread_rank, spread_top
from multinet.review_queue import QueueError, review_queue

N = 200


@pytest.fixture
def pair(make_run):
    """Two models' predictions of a real 200-frame run driven straight at 0.5: they differ most
    at 50, then 150, 100; the first is wrong most at 120."""
    path = make_run(n=N, encoding="jpeg", steer=np.full(N, 0.5), motor=np.full(N, 0.5))
    behavioral = np.zeros(N, int)
    a = np.full((N, 20), 0.5, np.float32)
    b = a.copy()
    for frame, gap in ((50, 0.4), (51, 0.39), (150, 0.3), (100, 0.2)):
        b[frame] += gap
    a[120, [9, 19]] = 0.9  # the first model's worst error
    config = MomentConfig()
    return {"multinet": RunPrediction.of(a, path, behavioral, config),
            "mtl": RunPrediction.of(b, path, behavioral, config)}


def test_ranked_by_disagreement_each_stretch_once(pair) -> None:
    q = review_queue(pair, "disagreement")
    frames = [e.frame for e in q.entries]
    assert frames[:3] == [50, 150, 100]  # 51 is 50's stretch: not listed again
    scores = [e.score for e in q.entries]
    assert scores == sorted(scores, reverse=True)
    d = disagreement(pair["multinet"].values, pair["mtl"].values)
    assert q.entries[0].score == pytest.approx(d[50]) == pytest.approx(0.16)
    assert set(q.entries[0].errors) == {"multinet", "mtl"}


def test_a_reviewed_moment_leaves_the_queue_and_its_neighbours_stay_out(pair) -> None:
    reviewed = np.zeros(N, bool)
    reviewed[50] = True
    q = review_queue(pair, "disagreement", reviewed=reviewed)
    frames = [e.frame for e in q.entries]
    assert frames[:2] == [150, 100] and 50 not in frames and 51 not in frames
    assert q.reviewed == 1


def test_ranked_by_error_where_ground_truth_exists(pair) -> None:
    q = review_queue(pair, "error")
    assert q.entries[0].frame == 120
    assert q.entries[0].errors["multinet"] == pytest.approx(pair["multinet"].error[120])
    late = [e.frame for e in q.entries if e.frame + 10 >= N]
    assert late == []  # no target past the end: never ranked


def test_disagreement_needs_two_models(pair) -> None:
    with pytest.raises(QueueError, match="two models"):
        review_queue({"multinet": pair["multinet"]}, "disagreement")
    one = review_queue({"multinet": pair["multinet"]}, "error")
    assert one.entries[0].disagreement is None
    with pytest.raises(QueueError, match="rank by"):
        review_queue(pair, "loudness")  # type: ignore[arg-type]


def test_spread_rank_is_spread_top_without_a_limit() -> None:
    rng = np.random.default_rng(0)
    score = rng.random(500)
    frames = np.arange(3, 490)
    ranked = spread_rank(score, frames)
    assert spread_top(score, frames, k=7) == ranked[:7]
    chosen = [f for f, _ in ranked]
    assert all(abs(a - b) >= 15 for i, a in enumerate(chosen) for b in chosen[:i])
    # every frame is within 15 of a peak at least as high: none was left out
    for f in frames:
        assert any(abs(f - c) < 15 and score[c] >= score[f] for c in chosen)
