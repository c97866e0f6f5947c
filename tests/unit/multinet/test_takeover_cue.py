"""The take-over cue's rule and the second opinion's disagreement (the prediction path's)."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.predict import disagreement
from multinet.takeover_cue import SecondOpinion, TakeoverCue


def test_the_cue_is_on_at_the_threshold_and_prompts_takeovers_within_the_window() -> None:
    cue = TakeoverCue(threshold=0.01, window_s=1.0, frame_rate=30.0)
    values = [0.0] * 10 + [0.02] * 5 + [0.0] * 100
    on = [cue.update(f, v, takeover=f in (20, 44, 45, 80)) for f, v in enumerate(values)]
    assert on[9:16] == [False, True, True, True, True, True, False]
    assert cue.onsets == [10] and cue.last_on == 14
    assert cue.prompted == [20, 44]  # 30 frames after the last cue frame (14) still counts
    assert cue.unprompted == [45, 80]
    s = cue.summary()
    assert s["cues"] == 1 and s["first_cue_frame"] == 10
    assert s["prompted_takeovers"] == 2 and s["unprompted_takeovers"] == 2
    assert cue.update(200, None) is False  # no second opinion: no cue


def test_a_cue_can_come_on_again_and_bad_thresholds_are_refused() -> None:
    cue = TakeoverCue(threshold=0.5)
    for f, v in enumerate([1, 0, 1, 1, 0, 1]):
        cue.update(f, v)
    assert cue.onsets == [0, 2, 5]
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="threshold"):
            TakeoverCue(threshold=bad)
    with pytest.raises(ValueError, match="window"):
        TakeoverCue(threshold=0.1, window_s=0)


def test_the_second_opinion_drives_with_the_first_and_keeps_the_disagreement() -> None:
    a = np.linspace(0.2, 0.8, 20)
    b = a + 0.1
    seen = []
    opinion = SecondOpinion(lambda x, m: (seen.append(("a", m)), a)[1],
                            lambda x, m: (seen.append(("b", m)), b)[1])
    assert opinion.latest is None
    out = opinion(np.zeros((12, 94, 168), np.float32), 2)
    np.testing.assert_array_equal(out, a)
    assert seen == [("a", 2), ("b", 2)]  # the same moment and mode
    assert opinion.latest == pytest.approx(float(disagreement(a[None], b[None])[0])) == \
        pytest.approx(0.01)

    def lacks_the_mode(x, m):  # noqa: ANN001, ANN202
        raise ValueError("was not trained on mode 'furtive'")

    broken = SecondOpinion(lambda x, m: a, lacks_the_mode)
    np.testing.assert_array_equal(broken(None, 2), a)  # the drive goes on
    assert broken.latest is None and "furtive" in broken.error
