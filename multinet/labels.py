"""Behavioral-mode labels edited over an immutable run, kept in a sidecar file beside it.

A run file is never rewritten, so a person's relabelling ("frames 120-340 are furtive") is stored
as a list of edits in `<run>.labels.json`. The effective modes are the recorded ones with the edits
applied in order. Every change bumps a version; an edit names the version it was made on, and an
edit made on an older version is refused, so two browser tabs cannot silently overwrite each other.
Saves are atomic (temporary file, fsync, rename), so a crash leaves the old or the new labels.

The sidecar stays small however long a person edits: once more than `2 * UNDO_DEPTH` edits are
kept, the oldest are folded into `base`, the effective modes they left as run-length segments
(only where they differ from the recording), and the newest `UNDO_DEPTH` stay undoable. An edit
then costs about the same at the 10,000th as at the 1,000th (issue 19 measured 19 ms at 1 and
239 ms at 3,900 through the API when every edit was kept; `benchmarks/labels_bench.py`).
A sidecar with a base is format version 2, which an older reader refuses rather than mislabel.

Beside mode edits the sidecar holds frame marks (`multinet.frame_marks`): exclusions (frames left
out of the data, with a reason), inclusions (an exclusion taken back) and review marks. They share
the version counter, the undo stack, the stale refusal, the atomic save and the fold. A sidecar
with any mark is format version 3, so a reader that knows only modes refuses it rather than train
on frames a person excluded; sidecars without marks are written as before.
"""

from __future__ import annotations

import fcntl
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from multinet.atomic import fsync_dir
from multinet.frame_marks import (
    ExcludeEdit,
    FoldedMarks,
    IncludeEdit,
    MarkEdit,
    ReviewEdit,
    check_reason,
    exclusion_segments,
    fold_marks,
    is_mark,
    mark_from_json,
    mark_to_json,
    mask_of,
    reviewed_mask,
    true_ranges,
)
from multinet.h5_safety import UnsafeFileError, parse_json
from multinet.links import LinkError, open_lock, refuse_link
from multinet.modes import to_segments
from multinet.runs import Run
from multinet.safe_open import read_regular

LABELS_FORMAT = "multinet-labels"
LABELS_VERSION = 3  # 3: frame marks present; 2: edits folded into `base`; else 1, as before
READS = (1, 2, 3)
LABELS_SUFFIX = ".labels.json"
UNDO_DEPTH = 100  # edits always undoable; up to twice as many are kept between folds
# A sidecar we write holds at most 2 * UNDO_DEPTH edits plus run-length segments: a few KB, and
# under 2 MB for a run of 100,000 frames whose every other frame was relabelled. A larger one is
# not ours, and parsing it would hold the interpreter: 56 MB of 600,000 edits took 24.6 s and
# stalled /health past 1 s (issue 25). It is refused, by its size, before it is parsed.
MAX_SIDECAR_BYTES = 8 << 20
AS_RECORDED = 255  # a frame no folded edit changed (modes are uint8 indices below 255)


class StaleLabelsError(Exception):
    """An edit was made on a version of the labels that someone else has since changed."""

    def __init__(self, made_on: int, current: int) -> None:
        super().__init__(
            f"the labels changed since you loaded them (your edit was made on version {made_on}, "
            f"they are now at version {current}); reload the labels and make the edit again"
        )
        self.made_on, self.current = made_on, current


class LabelFormatError(ValueError):
    """The sidecar file is unreadable or belongs to a different run."""


@dataclass(frozen=True)
class LabelEdit:
    """Frames [start, stop) set to behavioral mode `mode`, made on labels version `made_on`."""

    start: int
    stop: int
    mode: int
    made_on: int
    at: str = ""


@dataclass
class Labels:
    """A run's labels: `base` and `marks` (folded edits, as segments) then the undoable `edits`
    (mode edits and frame marks, one stack) in order."""

    run_id: str
    n_frames: int
    version: int = 0
    edits: list[LabelEdit | MarkEdit] = field(default_factory=list)
    base: list[tuple[int, int, int]] = field(default_factory=list)  # (start, stop, mode)
    folded: int = 0  # how many edits `base` and `marks` hold
    marks: FoldedMarks = field(default_factory=lambda: FoldedMarks([], []))

    def apply_to(self, recorded: np.ndarray) -> np.ndarray:
        """The effective per-frame behavioral modes: recorded modes with the edits in order."""
        out = np.array(recorded, dtype=np.uint8, copy=True)
        for start, stop, mode in self.base:
            out[start:stop] = mode
        for e in self.edits:
            if isinstance(e, LabelEdit):
                out[e.start : e.stop] = e.mode
        return out

    def exclusions(self) -> list[tuple[int, int, str]]:
        """The excluded frame ranges (start, stop, reason), in frame order."""
        return exclusion_segments(self.n_frames, self.marks.excluded, self.edits)

    def excluded(self, n: int | None = None) -> np.ndarray:
        """(n,) bool, n = the run's frames by default: True where a frame is excluded."""
        return mask_of(self.n_frames if n is None else n, self.exclusions())

    def reviewed(self, n: int | None = None) -> np.ndarray:
        """(n,) bool, n = the run's frames by default: True where a moment was reviewed."""
        return reviewed_mask(self.n_frames if n is None else n, self.marks.reviewed, self.edits)

    def reviewed_ranges(self) -> list[tuple[int, int]]:
        """The reviewed moments as maximal [start, stop) ranges."""
        return true_ranges(self.reviewed())

    def has_marks(self) -> bool:
        """Any frame mark, kept or folded: the sidecar is then format version 3."""
        return bool(self.marks.excluded or self.marks.reviewed
                    or any(is_mark(e) for e in self.edits))

    def fold(self, recorded: np.ndarray, keep: int = UNDO_DEPTH) -> None:
        """Fold all but the newest `keep` edits into `base`; the effective modes do not change."""
        cut = max(len(self.edits) - keep, 0)
        old, self.edits = self.edits[:cut], self.edits[cut:]
        if not old:
            return
        folded = Labels(self.run_id, self.n_frames, edits=old, base=self.base).apply_to(recorded)
        marked = np.where(folded != recorded, folded, AS_RECORDED)
        self.base = [(s.start, s.stop, s.value) for s in to_segments(marked)
                     if s.value != AS_RECORDED]
        self.marks = fold_marks(self.n_frames, self.marks, old)
        self.folded += len(old)

    def to_json(self) -> dict:
        marks = self.has_marks()
        data = {
            "format": LABELS_FORMAT,
            "format_version": 3 if marks else 2 if self.folded else 1,
            "run_id": self.run_id,
            "n_frames": self.n_frames,
            "version": self.version,
            # not asdict: it deep-copies, 5x slower
            "edits": [mark_to_json(e) if is_mark(e) else dict(vars(e)) for e in self.edits],
        }
        if self.folded:
            data |= {"folded": self.folded, "base": [list(seg) for seg in self.base]}
        if self.marks.excluded or self.marks.reviewed:
            data |= {"excluded": [list(seg) for seg in self.marks.excluded],
                     "reviewed": [list(seg) for seg in self.marks.reviewed]}
        return data


def labels_path(run_path: str | os.PathLike[str]) -> Path:
    """`drive.h5` -> `drive.labels.json`, in the same folder."""
    p = Path(run_path)
    return p.with_name(p.stem + LABELS_SUFFIX)


def _int(value: object, what: str) -> int:
    """A whole number as JSON writes one (not a string, float or bool), else TypeError."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"{what} must be a whole number, not {str(value)[:40]!r}")
    return value


def _edit(e: object) -> LabelEdit | MarkEdit:
    """One edit of a sidecar, its fields type-checked (range checks are load_labels')."""
    if not isinstance(e, dict):
        raise TypeError(f"an edit must be an object, not {type(e).__name__}")
    if "kind" in e:
        return mark_from_json(e)
    edit = LabelEdit(**e)
    for name in ("start", "stop", "mode", "made_on"):
        _int(getattr(edit, name), name)
    if not isinstance(edit.at, str):
        raise TypeError(f"at must be a string, not {str(edit.at)[:40]!r}")
    return edit


def _parse(data: object, source: Path) -> Labels:
    if (
        not isinstance(data, dict)
        or data.get("format") != LABELS_FORMAT
        or data.get("format_version") not in READS
    ):
        raise LabelFormatError(
            f"{source}: not a multinet labels file (versions {', '.join(map(str, READS))})"
        )
    try:
        edits = [_edit(e) for e in data["edits"]]
        base = [(_int(a, "start"), _int(b, "stop"), _int(m, "mode"))
                for a, b, m in data.get("base", [])]
        marks = FoldedMarks(
            [(_int(a, "start"), _int(b, "stop"), check_reason(r))
             for a, b, r in data.get("excluded", [])],
            [(_int(a, "start"), _int(b, "stop")) for a, b in data.get("reviewed", [])],
        )
        return Labels(str(data["run_id"]), int(data["n_frames"]), int(data["version"]), edits,
                      base, int(data.get("folded", 0)), marks)
    except (KeyError, TypeError, ValueError) as e:
        raise LabelFormatError(f"{source}: malformed labels file ({e})") from None


def load_labels(run: Run) -> Labels:
    """The labels of a run: empty (version 0) when nobody has edited it yet."""
    path = labels_path(run.path)
    _no_link(refuse_link, path, "labels sidecar")  # else a copied workspace reads any file
    if not path.exists():
        return Labels(run.run_id, len(run))
    try:
        # a regular file, opened without waiting: a FIFO here held a server thread forever
        raw = read_regular(path, MAX_SIDECAR_BYTES, "labels sidecar")
        if len(raw) > MAX_SIDECAR_BYTES:
            raise LabelFormatError(f"{path}: the labels file is over {MAX_SIDECAR_BYTES >> 20} "
                                   "MiB, larger than any this program writes; it is not read "
                                   "(move it away)")
        text = raw.decode("utf-8", errors="replace")
        # no depth scan: `_parse` accepts only its flat shape, and a bomb is a RecursionError
        data = parse_json(text, what="the labels", max_chars=MAX_SIDECAR_BYTES, max_depth=None)
    except (OSError, UnsafeFileError) as e:
        raise LabelFormatError(f"{path}: unreadable labels file ({e})") from None
    labels = _parse(data, path)
    if labels.run_id != run.run_id:
        raise LabelFormatError(
            f"{path}: labels belong to run {labels.run_id}, not to {run.path.name} ({run.run_id}); "
            "move the labels file away"
        )
    n, n_modes = len(run), len(run.behavioral_names)
    modes = [(e.start, e.stop, e.mode) for e in labels.edits if isinstance(e, LabelEdit)]
    for start, stop, mode in modes + labels.base:  # a hand-edited sidecar must not crash, or
        if not (0 <= start < stop <= n and 0 <= mode < n_modes):  # mislabel, a run
            raise LabelFormatError(
                f"{path}: edit of frames [{start}, {stop}) to mode {mode} does not fit a "
                f"run of {n} frames and {n_modes} modes; move the labels file away"
            )
    marks = [(e.start, e.stop, e.kind) for e in labels.edits if is_mark(e)]
    marks += [(a, b, "exclude") for a, b, _ in labels.marks.excluded]
    marks += [(a, b, "review") for a, b in labels.marks.reviewed]
    for start, stop, kind in marks:
        if not 0 <= start < stop <= n:
            raise LabelFormatError(
                f"{path}: {kind} mark of frames [{start}, {stop}) does not fit a run of {n} "
                "frames; move the labels file away"
            )
    return labels


def save_labels(path: Path, labels: Labels) -> None:
    """Write atomically: a reader (or a crash) sees the old file or the new one, never half."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            # dumps, not dump: json.dump always takes the pure-Python encoder
            fh.write(json.dumps(labels.to_json(), separators=(",", ":")))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def _no_link(check, path: Path, what: str):  # noqa: ANN001, ANN202 - a multinet.links check
    """A multinet.links check whose LinkError is a LabelFormatError, as label problems are."""
    try:
        return check(path, what)
    except LinkError as e:
        raise LabelFormatError(str(e)) from None


@contextmanager
def _locked(run: Run) -> Iterator[Labels]:
    """Hold an exclusive lock on the run's labels while reading, checking and writing them."""
    lock = labels_path(run.path).with_suffix(".lock")
    with os.fdopen(_no_link(open_lock, lock, "labels lock file"), "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield load_labels(run)
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _check_version(labels: Labels, version: int) -> None:
    if version != labels.version:
        raise StaleLabelsError(version, labels.version)


def _check_range(run: Run, start: int, stop: int) -> None:
    n = len(run)
    if not 0 <= start < stop <= n:
        raise ValueError(f"frame range [{start}, {stop}) is empty or outside the run's 0..{n}")


def _append(run: Run, make: Callable[[str], LabelEdit | MarkEdit], version: int,
            undo_depth: int) -> Labels:
    """Append the edit `make(at)` if the labels are still at `version`; fold; save atomically.

    More than `2 * undo_depth` kept edits are folded down to the newest `undo_depth`.
    """
    with _locked(run) as labels:
        _check_version(labels, version)
        labels.edits.append(make(datetime.now(timezone.utc).isoformat(timespec="seconds")))
        labels.version += 1
        if len(labels.edits) > 2 * undo_depth:
            labels.fold(run.behavioral, undo_depth)
        save_labels(labels_path(run.path), labels)
        return labels


def apply_edit(
    run: Run, start: int, stop: int, mode: int, *, version: int, undo_depth: int = UNDO_DEPTH
) -> Labels:
    """Set frames [start, stop) to `mode`, if the labels are still at `version`."""
    _check_range(run, start, stop)
    if not 0 <= mode < len(run.behavioral_names):
        names = ", ".join(f"{i} {name}" for i, name in enumerate(run.behavioral_names))
        raise ValueError(f"behavioral mode {mode} is not one of {names}")
    return _append(run, lambda at: LabelEdit(start, stop, mode, version, at), version, undo_depth)


def exclude_frames(
    run: Run, start: int, stop: int, reason: str = "", *, version: int,
    undo_depth: int = UNDO_DEPTH,
) -> Labels:
    """Exclude frames [start, stop) from the data (with `reason`), if still at `version`."""
    _check_range(run, start, stop)
    check_reason(reason)
    return _append(run, lambda at: ExcludeEdit(start, stop, reason, version, at), version,
                   undo_depth)


def include_frames(
    run: Run, start: int, stop: int, *, version: int, undo_depth: int = UNDO_DEPTH
) -> Labels:
    """Take frames [start, stop) back into the data, if the labels are still at `version`."""
    _check_range(run, start, stop)
    return _append(run, lambda at: IncludeEdit(start, stop, version, at), version, undo_depth)


def review_frames(
    run: Run, start: int, stop: int, reviewed: bool = True, *, version: int,
    undo_depth: int = UNDO_DEPTH,
) -> Labels:
    """Mark moments [start, stop) reviewed (or not), if the labels are still at `version`."""
    _check_range(run, start, stop)
    if not isinstance(reviewed, bool):
        raise ValueError(f"reviewed must be True or False, not {reviewed!r}")
    return _append(run, lambda at: ReviewEdit(start, stop, reviewed, version, at), version,
                   undo_depth)


def undo_edit(run: Run, *, version: int) -> Labels:
    """Take back the most recent edit, if the labels are still at `version`."""
    with _locked(run) as labels:
        _check_version(labels, version)
        if not labels.edits and labels.folded:
            raise ValueError(
                f"nothing more to undo: the {labels.folded} oldest edits were folded into the "
                f"labels (undo reaches back {UNDO_DEPTH} to {2 * UNDO_DEPTH} edits)"
            )
        if not labels.edits:
            raise ValueError("nothing to undo: the labels are as recorded")
        labels.edits.pop()
        labels.version += 1
        save_labels(labels_path(run.path), labels)
        return labels


def effective_behavioral(run: Run) -> np.ndarray:
    """Per-frame behavioral modes as a person last labelled them."""
    return load_labels(run).apply_to(run.behavioral)
