"""A physical cut of a run: keep some frame ranges and write them as a new run file.

Exclusions (`multinet.labels`) leave frames out of the data without touching the run. Some
people want the bad stretch gone from the file itself (to share a clean run, to save space), as
DonkeyCar's tub editor deletes ranges. `trim_run` writes the kept ranges as a new run through
`RunWriter`, so the file appears whole or not at all and is a valid run; the original is never
touched. What is carried over:

- frames: JPEG frames byte for byte (decoding and encoding again would lose quality each copy),
  raw frames as they are; the signals and recorded modes of the kept frames;
- timestamps as recorded, so a cut is a timestamp gap and no moment straddles it
  (`multinet.moments.valid_moments` refuses gaps);
- extra datasets: one with a row per frame (`sim/pose`, `sim/speed`) is cut the same way, any
  other (the world's geometry) copied whole; root attributes as they are, but `takeovers` re-based
  to the new frame numbers, and `curated` names the source run and the kept ranges;
- the labels: the effective modes, exclusions and review marks of the kept frames, re-based, as
  the new run's folded labels (in effect, not undoable: the new run's history starts here).
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from multinet.frame_marks import NOT_EXCLUDED, FoldedMarks, true_ranges
from multinet.labels import AS_RECORDED, Labels, labels_path, load_labels, save_labels
from multinet.modes import to_segments
from multinet.runs import Run, RunWriter, too_short

OWN_ATTRS = ("format", "format_version", "run_id", "created", "n_frames", "frame_rate", "source")


class CurateError(ValueError):
    """A cut that cannot be made as asked; the message says which range and why."""


def check_keep(keep: Sequence[tuple[int, int]], n: int) -> list[tuple[int, int]]:
    """The kept ranges [a, b), checked: non-empty, inside 0..n, ascending, not overlapping."""
    if not keep:
        raise CurateError("name at least one range to keep (--keep A:B)")
    out: list[tuple[int, int]] = []
    for a, b in keep:
        if not 0 <= a < b <= n:
            raise CurateError(f"keep {a}:{b} is empty or outside the run's frames 0..{n}")
        if out and a < out[-1][1]:
            raise CurateError(f"keep {a}:{b} overlaps or comes before keep {out[-1][0]}:"
                              f"{out[-1][1]}; give the ranges in frame order, apart")
        out.append((a, b))
    short = too_short(sum(b - a for a, b in out))
    if short:
        raise CurateError(f"the kept ranges hold {short}")
    return out


def kept_frames(keep: Sequence[tuple[int, int]]) -> np.ndarray:
    """(m,) int64: the source frame of each new frame."""
    return np.concatenate([np.arange(a, b, dtype=np.int64) for a, b in keep])


def rebased_labels(labels: Labels, recorded: np.ndarray, frames: np.ndarray,
                   run_id: str) -> Labels | None:
    """The labels of the kept `frames` as a new run's folded labels; None when nothing differs
    from the recording (no sidecar is needed)."""
    m = len(frames)
    effective = labels.apply_to(recorded)[frames]
    marked = np.where(effective != recorded[frames], effective, AS_RECORDED)
    base = [(s.start, s.stop, s.value) for s in to_segments(marked) if s.value != AS_RECORDED]
    codes = np.full(labels.n_frames, NOT_EXCLUDED, dtype=np.int32)
    reasons: dict[str, int] = {}
    for a, b, reason in labels.exclusions():
        codes[a:b] = reasons.setdefault(reason, len(reasons))
    names = list(reasons)
    excluded = [(s.start, s.stop, names[s.value]) for s in to_segments(codes[frames])
                if s.value != NOT_EXCLUDED]
    reviewed = true_ranges(labels.reviewed()[frames])
    if not (base or excluded or reviewed):
        return None
    return Labels(run_id, m, version=1, base=base, folded=labels.folded + len(labels.edits),
                  marks=FoldedMarks(excluded, reviewed))


def _rebased_attrs(attrs: dict[str, Any], frames: np.ndarray, source: str,
                   keep: list[tuple[int, int]]) -> dict[str, Any]:
    new_index = {int(f): k for k, f in enumerate(frames.tolist())}
    out = {k: v for k, v in attrs.items() if k not in OWN_ATTRS}
    if isinstance(out.get("takeovers"), list):  # frame numbers of a drive's takeovers
        out["takeovers"] = [{**t, "frame": new_index[t["frame"]]} for t in out["takeovers"]
                            if isinstance(t, dict) and isinstance(t.get("frame"), int)
                            and t["frame"] in new_index]
    out["curated"] = {"from_run_id": str(attrs.get("run_id", "")), "from_file": source,
                      "keep": [list(r) for r in keep]}
    return out


def trim_run(src: Path, dest: Path, keep: Sequence[tuple[int, int]],
             progress: Callable[[int, int], None] | None = None) -> Path:
    """Write the frames of `keep` of run `src` as a new run `dest` (with its labels sidecar).

    `dest` and its sidecar must not exist. The run is published atomically, then its sidecar;
    `progress(done, total)` is called as frames are copied.
    """
    dest = Path(dest)
    for path in (dest, labels_path(dest)):
        if path.exists():
            raise CurateError(f"{path} exists; a cut is written under a new name")
    with Run(src) as run:
        keep = check_keep(keep, len(run))
        labels = load_labels(run)  # a damaged sidecar stops the cut before anything is written
        frames = kept_frames(keep)
        run_id = uuid.uuid4().hex
        n = len(run)
        signals = {k: np.asarray(getattr(run, k))[frames]
                   for k in ("timestamps", "steer", "motor", "behavioral", "operation")}
        with RunWriter(dest, height=run.height, width=run.width, encoding=run.encoding,
                       frame_rate=run.frame_rate, source=str(run.attrs.get("source", "")),
                       attrs=_rebased_attrs(run.attrs, frames, Path(src).name, keep),
                       behavioral_names=run.behavioral_names,
                       operation_names=run.operation_names, run_id=run_id) as writer:
            read = run.jpeg if run.encoding == "jpeg" else run.frame  # JPEG: bytes as stored
            for k, f in enumerate(frames.tolist()):
                writer.append(read(f, "left"), read(f, "right"),
                              timestamp=float(signals["timestamps"][k]),
                              steer=float(signals["steer"][k]), motor=float(signals["motor"][k]),
                              behavioral=int(signals["behavioral"][k]),
                              operation=int(signals["operation"][k]))
                if progress is not None:
                    progress(k + 1, len(frames))
            for name in run.extra_datasets():
                data = run.dataset(name)
                per_frame = data is not None and data.ndim >= 1 and data.shape[0] == n
                writer.add_dataset(name, data[frames] if per_frame else data,
                                   run.dataset_attrs(name))
        carried = rebased_labels(labels, np.asarray(run.behavioral), frames, run_id)
    if carried is not None:
        save_labels(labels_path(dest), carried)
    return dest
