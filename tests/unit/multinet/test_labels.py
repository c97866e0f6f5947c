"""Label edits over an immutable run: versions, undo, stale refusal, saves that survive SIGKILL."""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import time
from pathlib import Path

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


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_labels_path_is_beside_the_run(tmp_path: Path) -> None:
    assert labels_path(tmp_path / "drive.h5") == tmp_path / "drive.labels.json"


def test_no_sidecar_means_the_recorded_modes(make_run) -> None:
    b = np.array([0, 0, 1, 1, 2, 2])
    with Run(make_run(n=6, behavioral=b)) as run:
        labels = load_labels(run)
        assert labels.version == 0 and labels.edits == [] and labels.n_frames == 6
        np.testing.assert_array_equal(effective_behavioral(run), b)
        assert not labels_path(run.path).exists()


def test_edits_apply_in_order_over_the_recorded_modes(make_run) -> None:
    path = make_run(n=10)
    before = _digest(path)
    with Run(path) as run:
        a = apply_edit(run, 2, 6, 2, version=0)
        b = apply_edit(run, 4, 8, 1, version=1)
        assert (a.version, b.version) == (1, 2)
        made = [(e.start, e.stop, e.mode, e.made_on) for e in b.edits]
        assert made == [(2, 6, 2, 0), (4, 8, 1, 1)]
    with Run(path) as run:  # read back from the sidecar by a fresh reader
        np.testing.assert_array_equal(effective_behavioral(run), [0, 0, 2, 2, 1, 1, 1, 1, 0, 0])
        np.testing.assert_array_equal(run.behavioral, np.zeros(10))  # recorded modes untouched
    assert _digest(path) == before  # the run file is never edited
    data = json.loads(labels_path(path).read_text())
    assert data["format"] == "multinet-labels" and data["version"] == 2


def test_stale_edit_is_refused_and_changes_nothing(make_run) -> None:
    with Run(make_run(n=10)) as run:
        tab_a, tab_b = load_labels(run).version, load_labels(run).version  # two browser tabs
        apply_edit(run, 0, 5, 1, version=tab_a)
        with pytest.raises(StaleLabelsError) as refused:
            apply_edit(run, 3, 9, 2, version=tab_b)
        message = str(refused.value)
        assert "version 0" in message and "now at version 1" in message and "reload" in message
        assert (refused.value.made_on, refused.value.current) == (0, 1)
        labels = load_labels(run)
        assert labels.version == 1 and len(labels.edits) == 1
        np.testing.assert_array_equal(effective_behavioral(run)[:6], [1, 1, 1, 1, 1, 0])


def test_undo(make_run) -> None:
    with Run(make_run(n=6)) as run:
        apply_edit(run, 0, 3, 2, version=0)
        apply_edit(run, 2, 6, 1, version=1)
        undone = undo_edit(run, version=2)
        assert undone.version == 3 and len(undone.edits) == 1
        np.testing.assert_array_equal(effective_behavioral(run), [2, 2, 2, 0, 0, 0])
        with pytest.raises(StaleLabelsError):
            undo_edit(run, version=2)  # an undo, too, names the version it was made on
        undo_edit(run, version=3)
        np.testing.assert_array_equal(effective_behavioral(run), np.zeros(6))
        with pytest.raises(ValueError, match="nothing to undo"):
            undo_edit(run, version=4)
        assert load_labels(run).version == 4


@pytest.mark.parametrize(
    "start, stop, mode, message",
    [(3, 3, 0, "empty or outside"), (-1, 2, 0, "outside"), (0, 11, 0, "outside the run's 0..10"),
     (0, 2, 3, "behavioral mode 3 is not one of 0 direct, 1 follow, 2 furtive")],
)
def test_bad_edits_are_refused(make_run, start: int, stop: int, mode: int, message: str) -> None:
    with Run(make_run(n=10)) as run:
        with pytest.raises(ValueError, match=message):
            apply_edit(run, start, stop, mode, version=0)
        assert not labels_path(run.path).exists()


def test_labels_of_another_run_are_refused(make_run, tmp_path: Path) -> None:
    a = make_run(n=5, name="a.h5")
    b = make_run(n=5, name="b.h5")
    with Run(a) as run:
        apply_edit(run, 0, 2, 1, version=0)
    labels_path(b).write_bytes(labels_path(a).read_bytes())
    with Run(b) as run, pytest.raises(LabelFormatError, match="labels belong to run"):
        effective_behavioral(run)


@pytest.mark.parametrize("text, message", [("{not json", "unreadable labels file"),
                                           ('{"format": "other"}', "not a multinet labels file"),
                                           ('{"format": "multinet-labels", "format_version": 1}',
                                            "malformed labels file")])
def test_broken_sidecar_is_a_clear_error(make_run, text: str, message: str) -> None:
    path = make_run(n=5)
    labels_path(path).write_text(text)
    with Run(path) as run, pytest.raises(LabelFormatError, match=message):
        load_labels(run)


@pytest.mark.parametrize("edit", [{"start": 0, "stop": 9, "mode": 1},
                                  {"start": 0, "stop": 2, "mode": 300}])
def test_sidecar_edits_that_do_not_fit_the_run_are_refused(make_run, edit: dict) -> None:
    path = make_run(n=5)
    with Run(path) as run:
        apply_edit(run, 0, 2, 1, version=0)
        data = json.loads(labels_path(path).read_text())
        data["edits"][0].update(edit)
        labels_path(path).write_text(json.dumps(data))
        with pytest.raises(LabelFormatError, match="does not fit a run of 5 frames and 3 modes"):
            effective_behavioral(run)


# --- kill safety: a child saves in a loop and is SIGKILLed at random moments ---------------


def _edit_number(k: int, n: int) -> tuple[int, int, int]:
    """The k-th edit the child makes: deterministic, so any saved state can be checked whole."""
    start = k % (n - 1)
    return start, min(n, start + 1 + k % 4), k % 3


def _save_forever(path: Path, n: int) -> None:
    run = Run(path)
    while True:
        version = load_labels(run).version
        apply_edit(run, *_edit_number(version, n), version=version)


def _assert_whole_state(run: Run, n: int) -> int:
    """The sidecar holds exactly the state after `version` saves: nothing half-written."""
    labels = load_labels(run)  # raises if the file were truncated or mixed
    assert len(labels.edits) == labels.version
    for k, e in enumerate(labels.edits):
        assert (e.start, e.stop, e.mode, e.made_on) == (*_edit_number(k, n), k)
    return labels.version


def test_killing_a_save_at_any_moment_leaves_old_or_new_labels(make_run) -> None:
    n = 50
    path = make_run(n=n)
    run = Run(path)
    run.close()
    rng = random.Random(7)
    versions = [0]
    deadline = time.monotonic() + 15  # a loaded machine fsyncs slowly: go on until enough saves
    while len(versions) <= 30 or (versions[-1] < 10 and time.monotonic() < deadline):
        pid = os.fork()
        if pid == 0:  # the child: save until killed, never return into pytest
            try:
                _save_forever(path, n)
            finally:
                os._exit(1)
        time.sleep(rng.uniform(0.002, 0.04))  # a save takes ~10 ms here (two fsyncs)
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status), "the child stopped by itself; see its error"
        with Run(path) as reader:
            versions.append(_assert_whole_state(reader, n))
    assert versions == sorted(versions)  # a kill never takes back a completed save
    assert versions[-1] >= 10, f"the child saved only {versions[-1]} times; the test proved little"
    leftovers = [p.name for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    assert all(name.startswith(".") for name in leftovers)  # killed temp files stay hidden
