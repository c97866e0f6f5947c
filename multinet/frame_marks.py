"""Frame marks beside the behavioral mode: frames excluded from the data, moments reviewed.

Cleaning data means saying "frames 400-520 are bad, leave them out" (the car was lifted, a camera
was covered, the driver swerved) and remembering which moments a person has already looked at.
Both are edits in the run's labels sidecar (`multinet.labels`), beside the mode edits: the same
version counter, one undo stack over every kind, the same stale refusal and atomic save.

Each kind paints frames [start, stop) in edit order, as a mode edit does: an exclusion marks its
frames excluded with its reason, an inclusion clears the mark, a review edit sets its frames
reviewed or not. Folding keeps the painted state as segments (`fold_marks`), so a sidecar stays
small however many marks a person makes. Which moments an exclusion removes is decided once, in
`multinet.moments.excluded_moments`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from multinet.modes import to_segments

MAX_REASON_CHARS = 200  # a reason is a few words shown on the timeline, not a document
NOT_EXCLUDED = -1  # the reason code of a frame no exclusion covers


@dataclass(frozen=True)
class ExcludeEdit:
    """Frames [start, stop) left out of training and evaluation, with an optional reason."""

    start: int
    stop: int
    reason: str
    made_on: int
    at: str = ""
    kind: ClassVar[str] = "exclude"


@dataclass(frozen=True)
class IncludeEdit:
    """Frames [start, stop) taken back into the data: any exclusion over them is cleared."""

    start: int
    stop: int
    made_on: int
    at: str = ""
    kind: ClassVar[str] = "include"


@dataclass(frozen=True)
class ReviewEdit:
    """Moments [start, stop) marked reviewed (or, with reviewed False, not reviewed)."""

    start: int
    stop: int
    reviewed: bool
    made_on: int
    at: str = ""
    kind: ClassVar[str] = "review"


MarkEdit = ExcludeEdit | IncludeEdit | ReviewEdit
KINDS: dict[str, type[MarkEdit]] = {k.kind: k for k in (ExcludeEdit, IncludeEdit, ReviewEdit)}


def is_mark(edit: object) -> bool:
    """Is this edit a frame mark (not a mode edit)?"""
    return isinstance(edit, (ExcludeEdit, IncludeEdit, ReviewEdit))


def check_reason(reason: object) -> str:
    """A reason as stored: a string of at most MAX_REASON_CHARS, else ValueError saying why."""
    if not isinstance(reason, str):
        raise ValueError(f"reason must be text, not {str(reason)[:40]!r}")
    if len(reason) > MAX_REASON_CHARS:
        raise ValueError(f"reason is {len(reason)} characters; at most {MAX_REASON_CHARS}")
    return reason


def mark_to_json(edit: MarkEdit) -> dict:
    return {"kind": edit.kind, **vars(edit)}


def mark_from_json(data: dict) -> MarkEdit:
    """One mark edit of a sidecar, its fields type-checked (TypeError or ValueError if not)."""
    fields = dict(data)
    cls = KINDS.get(fields.pop("kind", None))  # type: ignore[arg-type]
    if cls is None:
        raise ValueError(f"unknown edit kind {str(data.get('kind'))[:40]!r}")
    edit = cls(**fields)
    for name in ("start", "stop", "made_on"):
        value = getattr(edit, name)
        if not isinstance(value, int) or isinstance(value, bool):
            raise TypeError(f"{name} must be a whole number, not {str(value)[:40]!r}")
    if not isinstance(edit.at, str):
        raise TypeError(f"at must be a string, not {str(edit.at)[:40]!r}")
    if isinstance(edit, ExcludeEdit):
        check_reason(edit.reason)
    if isinstance(edit, ReviewEdit) and not isinstance(edit.reviewed, bool):
        raise TypeError(f"reviewed must be true or false, not {str(edit.reviewed)[:40]!r}")
    return edit


def exclusion_segments(
    n: int, base: Iterable[tuple[int, int, str]], edits: Iterable[object]
) -> list[tuple[int, int, str]]:
    """The excluded ranges (start, stop, reason) after `base` then the mark edits in order.

    Adjacent frames with the same reason form one range; mode edits among `edits` are skipped.
    """
    codes = np.full(n, NOT_EXCLUDED, dtype=np.int32)
    reasons: dict[str, int] = {}
    for start, stop, reason in base:
        codes[start:stop] = reasons.setdefault(reason, len(reasons))
    for e in edits:
        if isinstance(e, ExcludeEdit):
            codes[e.start : e.stop] = reasons.setdefault(e.reason, len(reasons))
        elif isinstance(e, IncludeEdit):
            codes[e.start : e.stop] = NOT_EXCLUDED
    names = list(reasons)
    return [(s.start, s.stop, names[s.value]) for s in to_segments(codes)
            if s.value != NOT_EXCLUDED]


def reviewed_mask(n: int, base: Iterable[tuple[int, int]], edits: Iterable[object]) -> np.ndarray:
    """(n,) bool: which moments are reviewed after `base` then the review edits in order."""
    out = np.zeros(n, dtype=bool)
    for start, stop in base:
        out[start:stop] = True
    for e in edits:
        if isinstance(e, ReviewEdit):
            out[e.start : e.stop] = e.reviewed
    return out


def mask_of(n: int, ranges: Iterable[tuple[int, int, str]]) -> np.ndarray:
    """(n,) bool: True on every frame of the ranges."""
    out = np.zeros(n, dtype=bool)
    for start, stop, _ in ranges:
        out[start:stop] = True
    return out


def true_ranges(mask: np.ndarray) -> list[tuple[int, int]]:
    """The maximal [start, stop) ranges where `mask` is True."""
    return [(s.start, s.stop) for s in to_segments(np.asarray(mask, dtype=np.uint8)) if s.value]


@dataclass
class FoldedMarks:
    """The marks of folded edits, as segments: what `Labels` stores beside its mode `base`."""

    excluded: list[tuple[int, int, str]]
    reviewed: list[tuple[int, int]]


def fold_marks(n: int, marks: FoldedMarks, old: list[object]) -> FoldedMarks:
    """`marks` with the mark edits among `old` painted in: what those edits left, as segments."""
    return FoldedMarks(exclusion_segments(n, marks.excluded, old),
                       true_ranges(reviewed_mask(n, marks.reviewed, old)))
