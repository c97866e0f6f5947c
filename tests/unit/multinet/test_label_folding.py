"""Label edits are folded so the sidecar stays small: effective modes, versions, undo of the
newest edits, stale refusal and the file format survive the fold."""

from __future__ import annotations

import json

import numpy as np
import pytest

from multinet.labels import (
    LabelFormatError,
    StaleLabelsError,
    apply_edit,
    effective_behavioral,
    labels_path,
    load_labels,
    undo_edit,
)
from multinet.runs import Run

DEPTH = 4  # fold when more than 8 edits are kept, down to the newest 4


def _edits(n: int, frames: int) -> list[tuple[int, int, int]]:
    rng = np.random.default_rng(3)
    out = []
    for _ in range(n):
        start = int(rng.integers(0, frames - 1))
        out.append((start, min(frames, start + int(rng.integers(1, 12))), int(rng.integers(0, 3))))
    return out


def _by_hand(recorded: np.ndarray, edits: list[tuple[int, int, int]]) -> np.ndarray:
    out = recorded.astype(np.uint8).copy()
    for start, stop, mode in edits:
        out[start:stop] = mode
    return out


def test_folding_keeps_the_effective_modes_and_bounds_the_sidecar(make_run) -> None:
    frames = 40
    recorded = np.repeat([0, 1, 2, 0], 10)
    edits = _edits(50, frames)
    with Run(make_run(n=frames, behavioral=recorded)) as run:
        sizes = []
        for k, edit in enumerate(edits):
            labels = apply_edit(run, *edit, version=k, undo_depth=DEPTH)
            assert labels.version == k + 1
            assert len(labels.edits) <= 2 * DEPTH
            expected = _by_hand(recorded, edits[: k + 1])
            np.testing.assert_array_equal(effective_behavioral(run), expected)
            sizes.append(labels_path(run.path).stat().st_size)
        assert labels.folded + len(labels.edits) == 50 and labels.folded > 0
        assert max(sizes[20:]) < 2 * max(sizes[:10])  # does not grow with the number of edits
        data = json.loads(labels_path(run.path).read_text())
        assert data["format_version"] == 2 and data["folded"] == labels.folded
        assert all(recorded[s:e].tolist() != [m] * (e - s) for s, e, m in data["base"])


def test_undo_reaches_the_kept_edits_then_says_why_it_stops(make_run) -> None:
    frames, recorded = 30, np.zeros(30, int)
    edits = _edits(2 * DEPTH + 1, frames)  # the last edit triggers a fold down to DEPTH
    with Run(make_run(n=frames, behavioral=recorded)) as run:
        for k, edit in enumerate(edits):
            apply_edit(run, *edit, version=k, undo_depth=DEPTH)
        version = len(edits)
        for back in range(1, DEPTH + 1):
            labels = undo_edit(run, version=version)
            version += 1
            assert labels.version == version
            np.testing.assert_array_equal(labels.apply_to(run.behavioral),
                                          _by_hand(recorded, edits[:-back]))
        with pytest.raises(ValueError, match=f"the {DEPTH + 1} oldest edits were folded"):
            undo_edit(run, version=version)
        with pytest.raises(StaleLabelsError):  # stale edits are still refused after a fold
            apply_edit(run, 0, 1, 1, version=version - 1, undo_depth=DEPTH)
        assert load_labels(run).version == version


def test_a_base_that_does_not_fit_the_run_is_refused(make_run) -> None:
    with Run(make_run(n=20)) as run:
        for k, edit in enumerate(_edits(2 * DEPTH + 1, 20)):
            apply_edit(run, *edit, version=k, undo_depth=DEPTH)
        path = labels_path(run.path)
        data = json.loads(path.read_text())
        data["base"].append([5, 99, 1])
        path.write_text(json.dumps(data))
        with pytest.raises(LabelFormatError, match=r"frames \[5, 99\) to mode 1 does not fit"):
            load_labels(run)


def test_a_sidecar_bomb_is_a_format_error_not_a_recursion(make_run) -> None:
    with Run(make_run(n=5)) as run:
        labels_path(run.path).write_text("[" * 200_000 + "]" * 200_000)
        with pytest.raises(LabelFormatError, match="unreadable labels file.*recursion"):
            load_labels(run)
