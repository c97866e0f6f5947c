"""A planned import: the run it will write, checked before any run of the batch is written.

An import of several tubs or bags first reads and checks every source (records, topics, names),
so a damaged third tub is reported before the first two are written; only then does each
`PlannedRun.write` stream its frames through `multinet.ingest`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from multinet.ingest import IngestReport

Progress = Callable[[int, int], None]


@dataclass
class PlannedRun:
    """One run to write: where, from what, roughly how many frames, and how."""

    path: Path
    source: str  # the tub, session or bag, in words
    frames: int  # left frames in the source (the run may drop some)
    write: Callable[[Progress | None], IngestReport]
    notes: list[str] = field(default_factory=list)  # what the importer decided (clips, maps)


__all__ = ["PlannedRun", "Progress"]
