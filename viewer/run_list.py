"""The runs list's summaries, kept per run file and labels version, so a list is cheap at scale.

RunStore keeps 32 runs open; a workspace of 500 runs would reopen every file on every list
request (measured: benchmarks/runs_list_bench.py). A summary depends only on the run file and
its labels sidecar, so it is kept under their two stamps (inode, mtime) and recomputed when
either changes; a list request then costs two `stat` calls a run.
"""

from __future__ import annotations

import logging
import threading

from multinet.labels import labels_path
from multinet.runs import RunFormatError
from viewer.schemas import RunPublic
from viewer.store import OpenRun, RunStore, stamp_of

log = logging.getLogger(__name__)


def run_public(entry: OpenRun) -> RunPublic:
    """A run as the list shows it: its summary under the effective labels."""
    state = entry.label_state()
    s, run = state.summary, entry.run
    return RunPublic(
        name=entry.name,
        frames=s.frames,
        duration_s=s.duration_s,
        mode_seconds=s.mode_seconds,
        corrections=len(s.corrections),
        correction_segments=[(c.start, c.stop) for c in s.corrections],
        autonomy=s.autonomy,
        width=run.width,
        height=run.height,
        frame_rate=run.frame_rate,
        labels_version=state.labels.version,
        run_id=run.run_id,
        source=str(run.attrs.get("source", "")),
        condition=str(run.attrs.get("condition", ""))[:64],
        created=str(run.attrs.get("created", ""))[:64],
    )


def unreadable(name: str, reason: str) -> RunPublic:
    """A run file that cannot be read: listed with its fields zero and the reason."""
    return RunPublic(
        name=name,
        frames=0,
        duration_s=0.0,
        mode_seconds={},
        corrections=0,
        correction_segments=[],
        autonomy=None,
        width=0,
        height=0,
        frame_rate=0.0,
        labels_version=0,
        run_id="",
        source="",
        error=reason,
    )


class RunList:
    """Every run's RunPublic, from cache when neither the file nor its labels changed."""

    def __init__(self, store: RunStore) -> None:
        self.store = store
        self._cache: dict[str, tuple[tuple, RunPublic]] = {}
        self._lock = threading.Lock()

    def warm(self) -> threading.Thread:
        """Summarize every run on a background thread, so the page's first list is quick
        (500 small runs took 21 s cold on the loaded 2-core machine, 0.3 s warm)."""
        thread = threading.Thread(target=self._warm, name="run-list-warm", daemon=True)
        thread.start()
        return thread

    def _warm(self) -> None:
        try:
            self.all()
        except Exception:  # a warm-up must never take the server down; the list request
            log.exception("summarizing the runs ahead of the first list failed")  # says why

    def all(self) -> list[RunPublic]:
        names = self.store.names()
        out = [self._one(name) for name in names]
        with self._lock:
            for gone in set(self._cache) - set(names):
                del self._cache[gone]
        return out

    def _one(self, name: str) -> RunPublic:
        try:
            path = self.store.path_of(name)
        except KeyError as e:  # RunNotFound: removed since the listing
            return unreadable(name, str(e))
        key = (path, stamp_of(path), stamp_of(labels_path(path)))
        with self._lock:
            cached = self._cache.get(name)
        if cached is not None and cached[0] == key:
            return cached[1]
        try:
            entry = self.store.get(name)
            problems = entry.run.value_problems()  # validate's own check of the signals
            public = run_public(entry) if not problems else unreadable(
                name, f"not a valid run: {problems[0]}"
                      f"{f' (and {len(problems) - 1} more)' if len(problems) > 1 else ''}; "
                      "`multinet-view validate` lists its problems")
        except (RunFormatError, ValueError, OSError, KeyError) as e:
            public = unreadable(name, str(e))
        with self._lock:
            self._cache[name] = (key, public)
        return public
