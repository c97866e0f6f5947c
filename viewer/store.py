"""Open runs, kept open: the server reads the same few runs over and over.

Opening an HDF5 file costs about a millisecond and a frame read 15 us, so the frame endpoint keeps
its runs open (a small LRU), and what derives from a run's labels (effective modes, summary) is
recomputed only when the sidecar file changes. A run file is immutable once written; a replaced
file (new inode or mtime) is reopened. A file that is not a readable run is remembered with its
reason until it changes, so a hostile file is examined once, not on every list request.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from multinet.labels import Labels, labels_path, load_labels
from multinet.provenance import excluded_frames, labels_digest
from multinet.runs import Run, RunFormatError, RunSummary
from viewer.workspace import Workspace

MAX_OPEN = 32


class RunNotFound(KeyError):
    """No run of that name in the workspace."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name

    def __str__(self) -> str:
        return f"no run named {self.name!r} in the workspace"


@dataclass
class LabelState:
    """A run's labels as of one version of the sidecar, and what follows from them."""

    labels: Labels
    behavioral: np.ndarray  # (N,) uint8, effective
    digest: str  # multinet.provenance.labels_digest of the effective modes and exclusions
    modes_digest: str  # the same of the effective modes alone: what predictions depend on
    summary: RunSummary


@dataclass
class OpenRun:
    name: str
    path: Path
    run: Run
    stamp: tuple[int, int]
    _labels: tuple[tuple[int, int] | None, LabelState] | None = field(default=None, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def label_state(self) -> LabelState:
        """Labels, effective modes and summary, recomputed only when the sidecar changed."""
        stamp = stamp_of(labels_path(self.path))
        with self._lock:
            if self._labels is not None and self._labels[0] == stamp:
                return self._labels[1]
            labels = load_labels(self.run)
            behavioral = labels.apply_to(self.run.behavioral)
            state = LabelState(
                labels,
                behavioral,
                labels_digest(behavioral, excluded_frames(labels, len(self.run))),
                labels_digest(behavioral, np.zeros(len(self.run), dtype=bool)),
                self.run.summary(behavioral),
            )
            self._labels = (stamp, state)
            return state


def stamp_of(path: Path) -> tuple[int, int] | None:
    """(inode, mtime in ns) of a file, or None when it is absent: has it changed?"""
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    return (st.st_ino, st.st_mtime_ns)


class RunStore:
    """Run name -> open run, thread-safe, with the workspace's run index refreshed on a miss."""

    def __init__(self, workspace: Workspace) -> None:
        self.workspace = workspace
        self._index: dict[str, Path] = {}
        self._open: OrderedDict[str, OpenRun] = OrderedDict()
        self._refused: dict[Path, tuple[tuple[int, int], str]] = {}
        self._opening: dict[str, threading.Lock] = {}  # one opener per run name
        self._lock = threading.Lock()

    def names(self) -> list[str]:
        """All run names, rescanning runs/ (a list request should see new runs)."""
        index = self.workspace.run_index()
        with self._lock:
            self._index = index
        return sorted(index)

    def path_of(self, name: str) -> Path:
        path = self._index.get(name)
        if path is None or not path.exists():
            index = self.workspace.run_index()
            with self._lock:
                self._index = index
            path = index.get(name)
        if path is None:
            raise RunNotFound(name)
        return path

    def get(self, name: str) -> OpenRun:
        """The open run; raises RunNotFound, or RunFormatError for a file that is not a run.

        Handlers run on the thread pool, so two requests may ask for a run not yet open: one
        opens it while the other waits (per name), else the second would replace the first's
        entry and close the file under its read.
        """
        entry = self._fresh(name)
        if entry is not None:
            return entry
        with self._lock:
            opening = self._opening.setdefault(name, threading.Lock())
        with opening:
            entry = self._fresh(name)
            if entry is not None:
                return entry
            path = self.path_of(name)
            stamp = stamp_of(path)
            if stamp is None:
                raise RunNotFound(name)
            entry = OpenRun(name, path, self._open_run(path, stamp), stamp)
            with self._lock:
                old = self._open.pop(name, None)
                self._open[name] = entry
                evicted = []
                while len(self._open) > MAX_OPEN:
                    evicted.append(self._open.popitem(last=False)[1])
        for gone in ([old] if old is not None else []) + evicted:
            gone.run.close()
        return entry

    def _fresh(self, name: str) -> OpenRun | None:
        """The open entry when its file has not changed since it was opened."""
        with self._lock:
            entry = self._open.get(name)
            if entry is not None:
                self._open.move_to_end(name)
        if entry is not None and stamp_of(entry.path) == entry.stamp:
            return entry
        return None

    def _open_run(self, path: Path, stamp: tuple[int, int]) -> Run:
        """`Run(path)`, or the RunFormatError it gave last time if the file has not changed."""
        with self._lock:
            refused = self._refused.get(path)
        if refused is not None and refused[0] == stamp:
            raise RunFormatError(refused[1])
        try:
            return Run(path)
        except RunFormatError as e:
            with self._lock:
                if len(self._refused) > 4 * MAX_OPEN:
                    self._refused.clear()
                self._refused[path] = (stamp, str(e))
            raise

    def close(self) -> None:
        with self._lock:
            for entry in self._open.values():
                entry.run.close()
            self._open.clear()
