"""Frame marks in the labels sidecar: exclusions, inclusions and review marks share the mode
edits' version, undo stack, stale refusal, fold and atomic save; old sidecars still read."""

from __future__ import annotations

import json
import os
import random
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from multinet import labels as labels_module
from multinet.frame_marks import MAX_REASON_CHARS
from multinet.labels import (
    LabelFormatError,
    StaleLabelsError,
    apply_edit,
    effective_behavioral,
    exclude_frames,
    include_frames,
    labels_path,
    load_labels,
    review_frames,
    undo_edit,
)
from multinet.runs import Run


def test_exclusions_paint_in_order_and_inclusions_clear(make_run) -> None:
    with Run(make_run(n=20)) as run:
        exclude_frames(run, 2, 8, "camera covered", version=0)
        exclude_frames(run, 6, 12, "lifted", version=1)
        labels = include_frames(run, 9, 10, version=2)
        assert labels.version == 3
        assert labels.exclusions() == [(2, 6, "camera covered"), (6, 9, "lifted"),
                                       (10, 12, "lifted")]
        mask = load_labels(run).excluded()  # read back from the sidecar
        assert mask.dtype == bool and mask.shape == (20,)
        assert np.flatnonzero(mask).tolist() == [2, 3, 4, 5, 6, 7, 8, 10, 11]
        assert load_labels(run).excluded(25).shape == (25,)
        np.testing.assert_array_equal(effective_behavioral(run), np.zeros(20))  # modes untouched


def test_review_marks_set_and_clear(make_run) -> None:
    with Run(make_run(n=10)) as run:
        review_frames(run, 0, 6, version=0)
        labels = review_frames(run, 2, 4, False, version=1)
        assert np.flatnonzero(labels.reviewed()).tolist() == [0, 1, 4, 5]
        assert load_labels(run).reviewed_ranges() == [(0, 2), (4, 6)]
        assert labels.exclusions() == []


def test_one_undo_stack_over_every_kind(make_run) -> None:
    with Run(make_run(n=10)) as run:
        apply_edit(run, 0, 4, 2, version=0)
        exclude_frames(run, 3, 7, "bad", version=1)
        review_frames(run, 0, 10, version=2)
        labels = undo_edit(run, version=3)  # the review goes first
        assert not labels.reviewed().any() and labels.exclusions() == [(3, 7, "bad")]
        labels = undo_edit(run, version=4)  # then the exclusion: its frames are back
        assert labels.exclusions() == [] and not labels.excluded().any()
        np.testing.assert_array_equal(effective_behavioral(run)[:5], [2, 2, 2, 2, 0])
        labels = undo_edit(run, version=5)
        np.testing.assert_array_equal(effective_behavioral(run), np.zeros(10))
        assert labels.version == 6


def test_stale_marks_are_refused_and_change_nothing(make_run) -> None:
    with Run(make_run(n=10)) as run:
        apply_edit(run, 0, 5, 1, version=0)
        for mark in (lambda: exclude_frames(run, 0, 3, version=0),
                     lambda: include_frames(run, 0, 3, version=0),
                     lambda: review_frames(run, 0, 3, version=0)):
            with pytest.raises(StaleLabelsError, match="now at version 1"):
                mark()
        labels = load_labels(run)
        assert labels.version == 1 and len(labels.edits) == 1 and not labels.has_marks()


@pytest.mark.parametrize("call, message", [
    (lambda run: exclude_frames(run, 4, 4, version=0), "empty or outside"),
    (lambda run: exclude_frames(run, 0, 11, version=0), "outside the run's 0..10"),
    (lambda run: include_frames(run, -1, 3, version=0), "outside"),
    (lambda run: review_frames(run, 0, 11, version=0), "outside"),
    (lambda run: exclude_frames(run, 0, 3, "x" * (MAX_REASON_CHARS + 1), version=0),
     f"at most {MAX_REASON_CHARS}"),
    (lambda run: exclude_frames(run, 0, 3, 5, version=0), "reason must be text"),
    (lambda run: review_frames(run, 0, 3, "yes", version=0), "True or False"),
])
def test_bad_marks_are_refused(make_run, call, message: str) -> None:
    with Run(make_run(n=10)) as run:
        with pytest.raises(ValueError, match=message):
            call(run)
        assert not labels_path(run.path).exists()


def test_format_version_3_only_when_a_mark_is_present(make_run) -> None:
    path = make_run(n=10)
    with Run(path) as run:
        apply_edit(run, 0, 2, 1, version=0)
        assert json.loads(labels_path(path).read_text())["format_version"] == 1
        exclude_frames(run, 4, 6, "glare", version=1)
        data = json.loads(labels_path(path).read_text())
        assert data["format_version"] == 3
        assert data["edits"][1] == {"kind": "exclude", "start": 4, "stop": 6, "reason": "glare",
                                    "made_on": 1, "at": data["edits"][1]["at"]}
        assert "kind" not in data["edits"][0]  # mode edits are written as before
        undo_edit(run, version=2)
        assert json.loads(labels_path(path).read_text())["format_version"] == 1


def test_a_reader_of_versions_1_and_2_refuses_a_sidecar_with_marks(make_run, monkeypatch) -> None:
    """An older multinet-view read versions (1, 2): it must refuse marks, not train on them."""
    path = make_run(n=10)
    with Run(path) as run:
        exclude_frames(run, 4, 6, version=0)
        monkeypatch.setattr(labels_module, "READS", (1, 2))
        with pytest.raises(LabelFormatError, match="not a multinet labels file"):
            load_labels(run)


def test_folding_keeps_exclusions_and_reviews(make_run) -> None:
    depth, n = 3, 40
    rng = random.Random(5)
    with Run(make_run(n=n)) as run:
        excluded, reviewed, modes = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.uint8)
        for version in range(40):
            start = rng.randrange(n - 1)
            stop = min(n, start + rng.randrange(1, 8))
            kind = version % 4
            if kind == 0:
                labels = exclude_frames(run, start, stop, f"r{version % 3}", version=version,
                                        undo_depth=depth)
                excluded[start:stop] = True
            elif kind == 1:
                labels = include_frames(run, start, stop, version=version, undo_depth=depth)
                excluded[start:stop] = False
            elif kind == 2:
                on = rng.random() < 0.7
                labels = review_frames(run, start, stop, on, version=version, undo_depth=depth)
                reviewed[start:stop] = on
            else:
                mode = rng.randrange(3)
                labels = apply_edit(run, start, stop, mode, version=version, undo_depth=depth)
                modes[start:stop] = mode
            assert len(labels.edits) <= 2 * depth
            back = load_labels(run)
            np.testing.assert_array_equal(back.excluded(), excluded)
            np.testing.assert_array_equal(back.reviewed(), reviewed)
            np.testing.assert_array_equal(effective_behavioral(run), modes)
        assert labels.folded > 0
        data = json.loads(labels_path(run.path).read_text())
        assert data["format_version"] == 3 and "excluded" in data and "reviewed" in data


@pytest.mark.parametrize("mark, message", [
    ({"kind": "exclude", "start": 0, "stop": 11, "reason": "", "made_on": 0, "at": ""},
     "exclude mark of frames .* does not fit a run of 10"),
    ({"kind": "review", "start": 3, "stop": 3, "reviewed": True, "made_on": 0, "at": ""},
     "review mark of frames .* does not fit a run of 10"),
    ({"kind": "delete", "start": 0, "stop": 2, "made_on": 0}, "malformed.*unknown edit kind"),
    ({"kind": "exclude", "start": 0, "stop": 2, "reason": 7, "made_on": 0},
     "malformed.*reason must be"),
    ({"kind": "review", "start": 0, "stop": 2, "reviewed": 1, "made_on": 0},
     "malformed.*reviewed must"),
    ({"kind": "include", "start": "0", "stop": 2, "made_on": 0},
     "malformed.*start must be a whole"),
    ({"kind": "include", "start": 0, "stop": 2, "made_on": 0, "extra": 1},
     "malformed.*unexpected"),
])
def test_hand_edited_marks_that_are_malformed_or_do_not_fit_are_refused(
    make_run, mark: dict, message: str
) -> None:
    path = make_run(n=10)
    with Run(path) as run:
        exclude_frames(run, 0, 2, version=0)
        data = json.loads(labels_path(path).read_text())
        data["edits"][0] = mark
        labels_path(path).write_text(json.dumps(data))
        with pytest.raises(LabelFormatError, match=message):
            load_labels(run)


# --- kill safety: a child saves exclusions in a loop and is SIGKILLed mid-save --------------


def _mark_number(k: int, n: int) -> tuple[int, int, str]:
    start = k % (n - 1)
    return start, min(n, start + 1 + k % 5), f"reason {k}"


def _exclude_forever(path: Path, n: int) -> None:
    run = Run(path)
    while True:
        version = load_labels(run).version
        exclude_frames(run, *_mark_number(version, n), version=version)


def _whole_state(path: Path, n: int) -> int:
    """The sidecar holds exactly the state after `version` saves: nothing half-written."""
    with Run(path) as run:
        labels = load_labels(run)
    assert len(labels.edits) == labels.version
    for k, e in enumerate(labels.edits):
        assert (e.start, e.stop, e.reason, e.made_on) == (*_mark_number(k, n), k)
    return labels.version


def test_killing_an_exclusion_save_leaves_old_or_new_state(make_run) -> None:
    """Each round waits until the child has saved once more, then kills it a random few ms
    later: a busy machine slows the saves but cannot make the test prove nothing."""
    n = 50
    path = make_run(n=n)
    rng = random.Random(11)
    versions = [0]
    for _ in range(12):
        pid = os.fork()
        if pid == 0:  # the child: save until killed, never return into pytest
            try:
                _exclude_forever(path, n)
            finally:
                os._exit(1)
        deadline = time.monotonic() + 20
        while _whole_state(path, n) <= versions[-1] and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.03))  # a save takes ~15 ms: land inside one
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status), "the child stopped by itself; see its error"
        versions.append(_whole_state(path, n))
    assert versions == sorted(versions) and versions[-1] >= 12
    leftovers = [p.name for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    assert all(name.startswith(".") for name in leftovers)  # killed temp files stay hidden
