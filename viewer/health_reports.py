"""The workspace's health report (multinet/health.py), cached per run and labels digest.

A run's report depends on its own signals and labels and on the other runs' speed profiles
(multinet.health judges each run against the rest). Both halves are cached: a run's histogram
under its run file's and labels sidecar's stamps, its report under those plus a digest of the
profile it was judged by. A label edit recomputes that run's histogram and report, and others'
reports only when the profile they are judged by moved. `multinet-view health` and the API
share this class.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable
from dataclasses import dataclass

from multinet.health import Histograms, RunData, RunHealth, add, histograms, run_health
from multinet.labels import labels_path
from multinet.runs import RunFormatError
from viewer.store import RunNotFound, RunStore, stamp_of

OnProgress = Callable[[int, int], None]  # (runs done, runs in all)


@dataclass(frozen=True)
class Unreadable:
    """A run the report could not read, and why."""

    run: str
    error: str


def _profile_digest(profile: Histograms) -> str:
    h = hashlib.sha1()
    for mode in sorted(profile):
        h.update(mode.encode() + b"\0" + profile[mode].round(6).tobytes())
    return h.hexdigest()[:16]


class HealthReports:
    """Health reports of a RunStore's runs, computed once per run and labels digest."""

    def __init__(self, store: RunStore) -> None:
        self.store = store
        self._hist: dict[str, tuple[tuple, Histograms]] = {}
        self._reports: dict[str, tuple[tuple, RunHealth]] = {}
        self._lock = threading.Lock()  # one computation at a time: a second caller then hits

    def _data(self, name: str) -> RunData:
        entry = self.store.get(name)
        return RunData.of(name, entry.run, entry.label_state().labels)

    def _histogram(self, name: str) -> tuple[tuple, Histograms]:
        """A run's histogram, kept under its file's and its sidecar's stamps: a cached report
        stats two files a run and opens none (the store keeps only 32 runs open)."""
        path = self.store.path_of(name)
        key = (path, stamp_of(path), stamp_of(labels_path(path)))
        cached = self._hist.get(name)
        if cached is not None and cached[0] == key:
            return cached
        self._hist[name] = (key, histograms(self._data(name)))
        return self._hist[name]

    def report(
        self, only: str | None = None, on_progress: OnProgress | None = None
    ) -> tuple[list[RunHealth], list[Unreadable]]:
        """Every run's report (or only the run `only`), and the runs that could not be read.

        Raises RunNotFound when `only` names no run.
        """
        names = self.store.names()
        if only is not None and only not in names:
            raise RunNotFound(only)
        with self._lock:
            hists: dict[str, tuple[tuple, Histograms]] = {}
            bad: list[Unreadable] = []
            total_steps = 2 * len(names) if only is None else len(names) + 1
            for i, name in enumerate(names):
                try:
                    hists[name] = self._histogram(name)
                except (RunFormatError, ValueError, OSError, KeyError) as e:
                    bad.append(Unreadable(name, str(e)))
                if on_progress:
                    on_progress(i + 1, total_steps)
            total: Histograms = {}
            for _, h in hists.values():
                total = add(total, h)
            out = []
            wanted = [only] if only is not None else list(hists)
            for j, name in enumerate(n for n in wanted if n in hists):
                key, own = hists[name]
                profile = add(total, own, -1.0)
                full_key = (*key, _profile_digest(profile))
                cached = self._reports.get(name)
                if cached is None or cached[0] != full_key:
                    report = run_health(self._data(name), profile)
                    cached = self._reports[name] = (full_key, report)
                out.append(cached[1])
                if on_progress:
                    on_progress(len(names) + j + 1, total_steps)
            for gone in set(self._hist) - set(names):
                self._hist.pop(gone, None)
                self._reports.pop(gone, None)
            if only is not None:
                bad = [b for b in bad if b.run == only]
            return out, bad
