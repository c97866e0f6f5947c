"""Optional per-frame signals a run may record beside the format's own: the car's speed
(`/sim/speed`, written by the simulator) and the lead car (`/sim/lead`).

A run file is a stranger's data (docs/SECURITY.md) and these datasets are optional: an imported
or real run has none, and a hostile one may store them in any shape or type. So a dataset that
is absent, of another shape, not numeric, declared larger than a reader loads, unreadable, or
(for the speed) in other units or not finite at every frame is *no signal*, never an error:
whoever asks (the health report, the page's speed plot) goes on without it.
"""

from __future__ import annotations

import numpy as np

from multinet.runs import Run

SPEED = "sim/speed"
SPEED_UNITS = "m/s"  # what the simulator writes in the dataset's `units` attribute
NUMERIC_KINDS = "fiu"  # float, signed and unsigned integer: bool, strings, compounds are not


def optional_signal(run: Run, name: str, shape: tuple[int, ...]) -> np.ndarray | None:
    """Dataset `name` as float64 when it has exactly `shape` and a numeric dtype, else None.

    The shape is checked from metadata before anything is read (`Run.dataset(shape=...)`), so a
    mis-shaped dataset costs no read. Values are not judged here: `/sim/lead` marks "no lead
    car" with NaN.
    """
    try:
        data = run.dataset(name, shape=shape)
    except (ValueError, OSError, KeyError, TypeError):  # RunFormatError; a damaged chunk; a path
        return None  # through a dataset ("sim" stored as a dataset, not a group)
    if data is None or data.dtype.kind not in NUMERIC_KINDS:  # the shape: Run.dataset checked it
        return None
    return np.asarray(data, dtype=np.float64)


def recorded_speed(run: Run) -> np.ndarray | None:
    """(N,) the car's speed at each frame in m/s, or None where the run records no usable one.

    None also when the dataset declares `units` other than m/s (a plot labelled m/s must not
    show km/h) or holds a value that is not finite (JSON has no NaN; a gap would be a guess).
    """
    speed = optional_signal(run, SPEED, (len(run),))
    if speed is None or not np.isfinite(speed).all():
        return None
    try:
        units = run.dataset_attrs(SPEED).get("units", SPEED_UNITS)
    except (ValueError, OSError):  # RunFormatError: an attribute past the reader's limits
        return None
    return speed if isinstance(units, str) and units == SPEED_UNITS else None


__all__ = ["SPEED", "SPEED_UNITS", "optional_signal", "recorded_speed"]
