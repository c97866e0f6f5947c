"""Is a model stale? Its recorded labels snapshot against the workspace's labels now.

A checkpoint's `provenance` (multinet.provenance.snapshot) names runs by file stem and id. The
runs are found by stem in the workspace listing (never by joining the stem onto a path), each
is confirmed by its run id, and its current digest is the store's, which `labels_digest`
computes once per sidecar version.
"""

from __future__ import annotations

from collections.abc import Mapping

from multinet.provenance import changed_runs
from multinet.runs import RunFormatError
from viewer.store import RunNotFound, RunStore
from viewer.workspace import SUBFOLDER_JOIN


def current_digests(store: RunStore, recorded: Mapping, names: list[str]) -> dict[str, str | None]:
    """run id -> its labels digest now, for the runs a snapshot names (None: not found)."""
    by_stem: dict[str, list[str]] = {}
    for name in names:
        by_stem.setdefault(name.split(SUBFOLDER_JOIN)[-1], []).append(name)
    out: dict[str, str | None] = {}
    for entry in recorded.get("runs", []):
        if not isinstance(entry, Mapping):
            continue
        run_id = str(entry.get("run_id"))
        out[run_id] = None
        for name in by_stem.get(str(entry.get("run")), []):
            try:
                open_run = store.get(name)
                if open_run.run.run_id == run_id:
                    out[run_id] = open_run.label_state().digest
                    break
            except (RunNotFound, RunFormatError, ValueError, OSError):
                continue
    return out


def staleness(store: RunStore, meta: Mapping, names: list[str]) -> tuple[bool | None, list[str]]:
    """(labels changed since training?, which runs); (None, []) when nothing was recorded."""
    recorded = meta.get("provenance")
    if not isinstance(recorded, Mapping) or not isinstance(recorded.get("runs"), list):
        return None, []
    changed = changed_runs(recorded, current_digests(store, recorded, names))
    return bool(changed), changed
