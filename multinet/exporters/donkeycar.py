"""A run -> a DonkeyCar tub v2, the layout `donkeycar.parts.tub_v2.Tub` reads.

The layout is DonkeyCar 5.1's `datastore_v2`, field by field (the committed fixture
tests/fixtures/tub_v2 was written by that library, and tests compare with it):

- `manifest.json`: five JSON lines: inputs, types, user metadata, manifest metadata
  (`created_at`, `sessions`), catalog metadata (`paths`, `current_index`, `max_len`,
  `deleted_indexes`);
- `catalog_N.catalog`: one record a line (`json.dumps(..., sort_keys=True)`), at most `max_len`
  (1000) records a catalog, with `catalog_N.catalog_manifest` (`created_at`, `line_lengths` in
  bytes with the newline, `path`, `start_index`);
- `images/<index>_cam_image_array_.jpg`: the left camera's stored JPEG bytes.

The values (docs/EXPORT.md): `user/angle` = 2 steer - 1, `user/throttle` = 2 motor - 1 (the
actuated values; also `pilot/angle` and `pilot/throttle` where the pilot drove); `user/mode`
`user` (expert, correctional) or `local` (autonomous); `behavior/label` the effective
behavioral mode; `_timestamp_ms` the capture time in whole milliseconds. DonkeyCar has one
camera and no correction mode: the right frames are not written, and a correction is a `user`
stretch between two pilot stretches, which is how `import donkeycar` reads it back.
"""

from __future__ import annotations

import json
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from multinet.exporters.common import (
    CONTROL_UNITS,
    ExportError,
    ExportRequest,
    RunContent,
    atomic_output,
    one_run,
    to_peer,
)
from multinet.modes import OperationMode
from multinet.runs import Run

IMAGE_KEY = "cam/image_array"
INPUTS = [IMAGE_KEY, "user/angle", "user/throttle", "user/mode", "pilot/angle",
          "pilot/throttle", "behavior/label"]
TYPES = ["image_array", "float", "float", "str", "float", "float", "str"]
MAX_LEN = 1000  # records per catalog, DonkeyCar's default
USER_MODE = {OperationMode.EXPERT: "user", OperationMode.AUTONOMOUS: "local",
             OperationMode.CORRECTIONAL: "user"}


def image_name(index: int, key: str = IMAGE_KEY) -> str:
    """DonkeyCar's image file name for a record (`Tub._image_file_name`)."""
    return "_".join([str(index), key.replace("/", "_"), ".jpg"])


def session_id(content: RunContent) -> str:
    """DonkeyCar's `YY-MM-DD_0`, dated by the run's first capture time where it is a date."""
    t0 = float(content.timestamps[0]) if content.timestamps.size else 0.0
    day = datetime.fromtimestamp(t0, timezone.utc) if t0 > 1e8 else datetime.now(timezone.utc)
    return f"{day:%y-%m-%d}_0"


def record(i: int, content: RunContent, ms: int, session: str) -> dict[str, Any]:
    """Record i as DonkeyCar's TubWriter would have written it."""
    op = OperationMode(int(content.operation[i]))
    angle = float(to_peer(content.steer[i]))
    throttle = float(to_peer(content.motor[i]))
    rec: dict[str, Any] = {
        "_index": i, "_session_id": session, "_timestamp_ms": ms, IMAGE_KEY: image_name(i),
        "user/angle": angle, "user/throttle": throttle, "user/mode": USER_MODE[op],
        "behavior/label": content.behavioral_names[int(content.behavioral[i])],
    }
    if op == OperationMode.AUTONOMOUS:  # the pilot drove: DonkeyCar records its values too
        rec["pilot/angle"], rec["pilot/throttle"] = angle, throttle
    return rec


def _line(obj: Any, *, sort: bool) -> str:
    return json.dumps(obj, allow_nan=False, sort_keys=sort) + "\n"


def export(request: ExportRequest) -> Path:
    """Write runs[0] as a new tub folder at request.out; returns the path."""
    run_path = one_run(request, "a DonkeyCar tub")
    out = Path(request.out)
    with Run(run_path) as run:
        content = RunContent.of(run)
        ms = np.round(content.timestamps * 1000).astype(np.int64)
        if ms.size > 1 and (np.diff(ms) <= 0).any():
            k = int(np.flatnonzero(np.diff(ms) <= 0)[0])
            raise ExportError(f"{run_path}: frames {k} and {k + 1} fall in one millisecond; a "
                              "tub stores whole milliseconds")
        session = session_id(content)
        created = time.time()
        n = len(run)
        with atomic_output(out, overwrite=False, folder=True) as tmp:
            (tmp / "images").mkdir(parents=True)
            paths = []
            for c, start in enumerate(range(0, max(n, 1), MAX_LEN)):
                stop = min(start + MAX_LEN, n)
                lines = [_line(record(i, content, int(ms[i]), session), sort=True)
                         for i in range(start, stop)]
                name = f"catalog_{c}.catalog"
                (tmp / name).write_text("".join(lines), encoding="utf-8")
                (tmp / f"catalog_{c}.catalog_manifest").write_text(_line({
                    "created_at": created, "line_lengths": [len(x.encode()) for x in lines],
                    "path": f"catalog_{c}.catalog_manifest", "start_index": start}, sort=True),
                    encoding="utf-8")
                paths.append(name)
                for i in range(start, stop):
                    (tmp / "images" / image_name(i)).write_bytes(run.jpeg(i, "left"))
                    if i % 64 == 0:
                        request.tick((i + 1) / n)
            manifest = [
                _line(INPUTS, sort=False), _line(TYPES, sort=False),
                _line({"source": "multinet-view export", "run": content.name,
                       "run_id": content.run_id, "units": {
                           "user/angle": CONTROL_UNITS["steer"],
                           "user/throttle": CONTROL_UNITS["motor"]}}, sort=False),
                _line({"created_at": created, "sessions": {
                    "all_full_ids": [session], "last_id": 0, "last_full_id": session}},
                    sort=False),
                _line({"paths": paths, "current_index": n, "max_len": MAX_LEN,
                       "deleted_indexes": []}, sort=False),
            ]
            (tmp / "manifest.json").write_text("".join(manifest), encoding="utf-8")
            request.tick(1.0)
    return out


__all__ = ["INPUTS", "MAX_LEN", "TYPES", "export", "image_name", "record"]
