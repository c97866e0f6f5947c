"""Which labels a model learned from: one digest of a run's effective labels and exclusions.

A run file never changes, but its labels do (multinet/labels.py keeps edits in a sidecar), so a
model trained on Monday and the run as labelled on Tuesday may disagree. Training records, per
run, the run id, the sidecar's version and `labels_digest` of what it trained on; the viewer
computes the same digest now and calls the model stale when any differ. The digest covers the
effective behavioral modes and the excluded frames, not the version number: undoing an edit
brings the old digest back, and a model trained before the edit is current again.

`labels_digest` is the one function that computes it: the viewer's caches (viewer/store.py) key
on it too, so a prediction, a health report and a model's provenance agree on "these labels".
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from multinet.labels import Labels, load_labels
from multinet.runs import Run

PROVENANCE_VERSION = 1  # bump when the digest's input changes: old digests then all differ
DIGEST_CHARS = 16  # 64 bits: a cache key and a comparison, not a signature


def excluded_frames(labels: Labels, n_frames: int) -> np.ndarray:
    """(n,) bool: frames a person excluded from training (the sidecar's exclusion ranges).

    The one place health, provenance and the server's label digests read exclusions from.
    """
    return labels.excluded(n_frames)


def labels_digest(behavioral: np.ndarray, excluded: np.ndarray) -> str:
    """A short hex digest of effective per-frame modes and the excluded frames."""
    h = hashlib.sha256(f"multinet-labels-digest/{PROVENANCE_VERSION}/".encode())
    h.update(np.ascontiguousarray(behavioral, dtype=np.uint8).tobytes())
    h.update(np.packbits(np.asarray(excluded, dtype=bool)).tobytes())
    return h.hexdigest()[:DIGEST_CHARS]


def run_labels(run: Run, labels: Labels | None = None) -> dict:
    """One run's entry of a snapshot: file name, run id, labels version and digest."""
    labels = load_labels(run) if labels is None else labels
    behavioral = labels.apply_to(run.behavioral)
    return {
        "run": run.path.stem,
        "run_id": run.run_id,
        "labels_version": labels.version,
        "digest": labels_digest(behavioral, excluded_frames(labels, len(run))),
    }


def snapshot(paths: Sequence[str | os.PathLike[str]]) -> dict:
    """What a model trains on: every run's labels entry and one digest over all of them."""
    entries = []
    for path in paths:
        with Run(Path(path)) as run:
            entries.append(run_labels(run))
    return {"version": PROVENANCE_VERSION, "runs": entries, "digest": combined(entries)}


def combined(entries: Sequence[Mapping]) -> str:
    """One digest over a snapshot's runs (order-free: the same runs listed differently agree)."""
    pairs = sorted((str(e.get("run_id")), str(e.get("digest"))) for e in entries)
    return hashlib.sha256(json.dumps(pairs).encode()).hexdigest()[:DIGEST_CHARS]


def changed_runs(recorded: Mapping, current: Mapping[str, str | None]) -> list[str]:
    """Runs of a recorded snapshot whose labels differ now: `current` maps run id -> digest.

    A run that is not in the workspace (None) is left out: nothing here was relabelled. The
    shipped sample models were trained on an hour of driving kept out of the repository, and
    "labels changed since training" on them would say what did not happen.
    """
    out = []
    for entry in recorded.get("runs", []) if isinstance(recorded, Mapping) else []:
        if not isinstance(entry, Mapping):
            continue
        now = current.get(str(entry.get("run_id")))
        if now is not None and now != entry.get("digest"):
            out.append(str(entry.get("run", entry.get("run_id"))))
    return out


def trained_runs(meta: Mapping, paths: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """Those of `paths` (readable runs) that a checkpoint's provenance says it trained on.

    Matched by run id (a copied or renamed file is the same run); empty when the checkpoint
    records no runs (trained before provenance) or none of them is here. The int8 gate
    calibrates and checks a model on the runs of its own split, not on unrelated ones.
    """
    provenance = meta.get("provenance") if isinstance(meta, Mapping) else None
    entries = provenance.get("runs", []) if isinstance(provenance, Mapping) else []
    ids = {str(e.get("run_id")) for e in entries if isinstance(e, Mapping) and e.get("run_id")}
    if not ids:
        return []
    found = []
    for path in map(Path, paths):
        with Run(path) as run:
            if str(run.run_id) in ids:
                found.append(path)
    return found
