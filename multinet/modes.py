"""Behavioral and operation modes, and the run-length segments they form over a run.

The paper labels every frame with one behavioral mode (what the car should do) and one operation
mode (who is driving). Runs store them per frame as small integers; people think of them as
segments ("frames 120-340 are furtive"), so both forms and the conversions live here.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


class BehavioralMode(IntEnum):
    """What the car is asked to do; the index is the channel of the 3x13x26 one-hot mode tensor."""

    DIRECT = 0  # follow the path
    FOLLOW = 1  # follow a lead car, keep the gap
    FURTIVE = 2  # creep slowly close to boundaries, speed up where there are none


class OperationMode(IntEnum):
    """Who drives: the human expert, the network, or a human correcting the network."""

    EXPERT = 0
    AUTONOMOUS = 1
    CORRECTIONAL = 2


BEHAVIORAL_NAMES: tuple[str, ...] = tuple(m.name.lower() for m in BehavioralMode)
OPERATION_NAMES: tuple[str, ...] = tuple(m.name.lower() for m in OperationMode)


def parse_behavioral(name: str) -> BehavioralMode:
    """Accept 'direct', 'follow', 'furtive' (any case); raise ValueError naming the choices."""
    try:
        return BehavioralMode[name.strip().upper()]
    except KeyError:
        raise ValueError(
            f"unknown behavioral mode {name!r}; choose one of {', '.join(BEHAVIORAL_NAMES)}"
        ) from None


@dataclass(frozen=True)
class Segment:
    """Frames [start, stop) that share one mode value."""

    start: int
    stop: int
    value: int

    @property
    def length(self) -> int:
        return self.stop - self.start


def to_segments(values: np.ndarray) -> list[Segment]:
    """Run-length encode per-frame mode values into maximal segments."""
    values = np.asarray(values)
    if values.size == 0:
        return []
    change = np.flatnonzero(values[1:] != values[:-1]) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [values.size]))
    return [Segment(int(a), int(b), int(values[a])) for a, b in zip(starts, stops, strict=True)]


def from_segments(segments: list[Segment], n: int, fill: int = 0) -> np.ndarray:
    """Per-frame uint8 values of length n; frames no segment covers get `fill`."""
    out = np.full(n, fill, dtype=np.uint8)
    for seg in segments:
        out[max(seg.start, 0) : min(seg.stop, n)] = seg.value
    return out


def frame_durations(timestamps: np.ndarray) -> np.ndarray:
    """Seconds each frame stands for: the gap to the next frame, the median gap for the last.

    Gaps longer than two median periods (dropped frames, session breaks) count one period, so a
    pause in recording is not counted as driving.
    """
    t = np.asarray(timestamps, dtype=np.float64)
    if t.size < 2:
        return np.full(t.size, 1 / 30)
    gaps = np.diff(t)
    period = float(np.median(gaps))
    gaps = np.where(gaps > 2 * period, period, gaps)
    return np.append(gaps, period)


def correction_segments(operation: np.ndarray) -> list[Segment]:
    """The segments in which a human corrected the network (operation mode correctional)."""
    return [s for s in to_segments(operation) if s.value == OperationMode.CORRECTIONAL]


def autonomy_percent(operation: np.ndarray, timestamps: np.ndarray) -> float | None:
    """Autonomy % = (1 - correction time / elapsed time) x 100, as the paper defines it.

    Elapsed time is the time the network was in charge or being corrected (operation modes
    autonomous and correctional); expert driving is not an autonomy trial. None when the run has
    no such frames, since autonomy is undefined for a purely expert run.
    """
    op = np.asarray(operation)
    dur = frame_durations(timestamps)
    trial = (op == OperationMode.AUTONOMOUS) | (op == OperationMode.CORRECTIONAL)
    elapsed = float(dur[trial].sum())
    if elapsed <= 0:
        return None
    corrected = float(dur[op == OperationMode.CORRECTIONAL].sum())
    return (1.0 - corrected / elapsed) * 100.0
