"""Runs for health-report tests: a sample run's real signals, some replaced, in a new file.

The frames are small and blank (the report reads signals only), so a copy costs milliseconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multinet.runs import Run, RunWriter

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "runs"


def copy_run(src: Path, dst: Path, *, motor: np.ndarray | None = None,
             timestamps: np.ndarray | None = None, steer: np.ndarray | None = None,
             behavioral: np.ndarray | None = None, size: tuple[int, int] = (8, 8),
             attrs: dict | None = None, source: str = "test") -> Path:
    """A new run file with `src`'s signals (some replaced), its sim/lead and, unless the motor
    is replaced (the speed would contradict it), its sim/speed."""
    with Run(src) as r:
        t = r.timestamps if timestamps is None else timestamps
        s = r.steer if steer is None else steer
        m = r.motor if motor is None else motor
        b = r.behavioral if behavioral is None else behavioral
        o = r.operation
        extra = {k: r.dataset(k) for k in ("sim/lead", "sim/speed")}
        keep = {k: r.attrs[k] for k in ("condition", "created") if k in r.attrs}
    if motor is not None:
        extra.pop("sim/speed")
    blank = np.zeros((*size, 3), np.uint8)
    with RunWriter(dst, height=size[0], width=size[1], source=source,
                   attrs={**keep, **(attrs or {})}) as w:
        for i in range(len(t)):
            w.append(blank, blank, timestamp=float(t[i]), steer=float(s[i]), motor=float(m[i]),
                     behavioral=int(b[i]), operation=int(o[i]))
        for k, v in extra.items():
            if v is not None:
                w.add_dataset(k, v)
    return dst


def flicker_run(dst: Path, size: tuple[int, int] = (8, 8)) -> Path:
    """sim-01 (direct) with frames 400-409 labelled furtive: a mis-click's flicker."""
    src = SAMPLE / "sim-01-direct-day-expert.h5"
    with Run(src) as r:
        b = np.array(r.behavioral)
    b[400:410] = 2
    return copy_run(src, dst, behavioral=b, size=size)
