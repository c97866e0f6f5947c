"""Progress of a command run as a server job, as JSON lines the server reads.

A command need not know it runs under the server: `viewer.job_worker` turns every tqdm bar into
progress events on its own. A command that has more to say (an epoch's loss, the checkpoint it
wrote) calls `report(...)`, which writes one JSON line to the file the worker names in the
environment variable `MULTINET_VIEW_EVENTS`, and does nothing when run from a terminal.
"""

from __future__ import annotations

import json
import os
import threading
import time
from typing import Any

EVENTS_ENV = "MULTINET_VIEW_EVENTS"
_lock = threading.Lock()


def report(progress: float | None = None, message: str | None = None, **result: Any) -> None:
    """Tell the server how far the job is (0..1), what it is doing, and results so far.

    `result` keys (JSON-serialisable values) are merged into the job's `result`, e.g.
    `report(1.0, "done", checkpoint="models/multinet_s0.safetensors")`.
    """
    path = os.environ.get(EVENTS_ENV)
    if not path:
        return
    event: dict[str, Any] = {"t": time.time()}
    if progress is not None:
        event["progress"] = min(max(float(progress), 0.0), 1.0)
    if message is not None:
        event["message"] = str(message)
    if result:
        event["result"] = result
    _write(path, event)


def report_written(paths: list[str]) -> None:
    """Tell the server which files this job wrote (viewer.job_worker records them)."""
    path = os.environ.get(EVENTS_ENV)
    if path:
        _write(path, {"t": time.time(), "written": paths})


def _write(path: str, event: dict[str, Any]) -> None:
    line = json.dumps(event, default=str) + "\n"
    with _lock, open(path, "a") as fh:  # one write of one line: the reader never sees half
        fh.write(line)


__all__ = ["EVENTS_ENV", "report", "report_written"]
