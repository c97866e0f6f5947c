"""When to take over: the live disagreement between the driving model and a second model, a cue
above a threshold, and which takeovers the cue prompted.

LeRobot's guidance is to intervene "when the robot is hesitating or showing uncertain
behaviour"; two networks trained on the same data that disagree about the same moment are a
measure of that. The disagreement is `multinet.predict.disagreement` (the mean squared
difference of the 20 outputs), the same number the review queue ranks recorded runs by.

- `SecondOpinion` is a drive policy: it drives with the first model and asks the second about
  the same moment (the same input tensor, the same behavioral mode), keeping the disagreement.
  Wrapped in the live drive's `LatestPrediction`, both networks run off the control loop.
- `TakeoverCue` is the rule: the cue is on while the disagreement is at or above `threshold`;
  a takeover is *prompted* when the cue was on at some frame of the `window_s` seconds before
  it (the cue's frame included). Takeovers without a cue in that window are counted too, so
  the result says how many of a person's takeovers the cue came before.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from multinet.predict import disagreement

Policy = Callable[[Any, int], Sequence[float]]
WINDOW_S = 2.0  # seconds between a cue and a takeover it is taken to have prompted


class SecondOpinion:
    """Drive with `first`; ask `second` about the same moment; keep their disagreement.

    A second model that cannot answer (it lacks the mode, say) leaves the disagreement None and
    says why in `error`; the drive goes on with the first.
    """

    def __init__(self, first: Policy, second: Policy) -> None:
        self.first, self.second = first, second
        self._lock = threading.Lock()
        self._latest: float | None = None
        self.error: str | None = None

    def __call__(self, images: Any, mode: int) -> np.ndarray:
        ours = np.asarray(self.first(images, mode), dtype=np.float64).reshape(-1)  # (20,)
        value: float | None = None
        try:
            theirs = np.asarray(self.second(images, mode), dtype=np.float64).reshape(-1)
            value = float(disagreement(ours[None], theirs[None])[0])
            self.error = None
        except Exception as e:  # noqa: BLE001 - the second opinion is optional; the drive goes on
            self.error = f"the second model cannot answer: {e}"
        with self._lock:
            self._latest = value if value is not None and math.isfinite(value) else None
        return ours

    @property
    def latest(self) -> float | None:
        """The disagreement of the newest moment both models answered; None before or when the
        second one could not."""
        with self._lock:
            return self._latest

    def attach(self, episode: Any) -> None:  # SteppedDrive hands policies their episode
        for p in (self.first, self.second):
            if hasattr(p, "attach"):
                p.attach(episode)


@dataclass
class TakeoverCue:
    """The cue's rule and its record over one drive (frames at `frame_rate`)."""

    threshold: float
    window_s: float = WINDOW_S
    frame_rate: float = 30.0
    on: bool = False
    last_on: int | None = None  # the latest frame the cue was on
    onsets: list[int] = field(default_factory=list)  # frames where the cue came on
    prompted: list[int] = field(default_factory=list)  # takeovers with a cue in the window
    unprompted: list[int] = field(default_factory=list)  # takeovers without one

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"the cue threshold must be a positive number, got {self.threshold}")
        if not (math.isfinite(self.window_s) and self.window_s > 0):
            raise ValueError(f"the cue window must be positive seconds, got {self.window_s}")

    @property
    def window_frames(self) -> int:
        return max(1, round(self.window_s * self.frame_rate))

    def update(self, frame: int, value: float | None, takeover: bool = False) -> bool:
        """The cue at `frame` given the disagreement `value`; `takeover`: a person took over at
        this frame. Returns whether the cue is on."""
        now = value is not None and value >= self.threshold
        if now and not self.on:
            self.onsets.append(frame)
        self.on = now
        if now:
            self.last_on = frame
        if takeover:
            recent = self.last_on is not None and frame - self.last_on <= self.window_frames
            (self.prompted if recent else self.unprompted).append(frame)
        return now

    def summary(self) -> dict[str, Any]:
        """What the drive's result says about the cue."""
        return {"threshold": self.threshold, "window_s": self.window_s,
                "cues": len(self.onsets),
                "first_cue_frame": self.onsets[0] if self.onsets else None,
                "prompted_takeovers": len(self.prompted),
                "unprompted_takeovers": len(self.unprompted),
                "prompted_frames": list(self.prompted)}


__all__ = ["WINDOW_S", "SecondOpinion", "TakeoverCue"]
