"""Asynchronous timestamped streams -> one synchronized run, as the paper's "processed,
interpolated, synchronized" data.

A car records its cameras, its steering and motor commands and its mode switches each at its own
rate and on its own schedule. A run has one row per left-camera frame, so everything is brought
onto the left camera's timestamps:

- steer and motor are linearly interpolated between the samples that bracket the frame; a frame
  whose bracketing samples are not both within the tolerance is dropped (and counted), so a
  signal is never invented across a hole in its recording; a frame before the signal's first
  sample or after its last is kept when that sample is at most one signal period (and the
  tolerance) away, with that sample's value held;
- the right frame is the one nearest in time; a left frame with no right frame near enough is
  dropped, since the two would not be a stereo pair;
- modes are held from their last value (a mode is a switch, interpolating it means nothing);
- gaps in the left camera (a jump of more than `gap_factor` median periods) are reported and
  kept as jumps in the run's timestamps, never filled.

Importers (DonkeyCar tubs, ROS bags) turn their records into streams and call `ingest`. Signals
that a source publishes only on change must be held by the importer (one sample per frame), since
here a long silence reads as missing data.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from multinet.modes import BEHAVIORAL_NAMES, OPERATION_NAMES
from multinet.runs import MIN_RUN_FRAMES, Encoding, RunWriter

INGEST_VERSION = 1
RESIZE_METHOD = "centre crop to the target aspect ratio, then bilinear (antialiased) resize"


class IngestError(ValueError):
    """The streams cannot make a run; the message names the stream, the value and the fix."""


@dataclass
class FrameStream:
    """Camera frames: timestamps (N,) float64 seconds; get(i) -> HxWx3 uint8 frame i.

    `get` is called lazily, one frame at a time, so a long recording need not be loaded whole.
    """

    timestamps: np.ndarray
    get: Callable[[int], np.ndarray]


@dataclass
class SignalStream:
    """A control signal: timestamps (N,) float64 seconds, values (N,) floats already in [0, 1]."""

    timestamps: np.ndarray
    values: np.ndarray


@dataclass
class ModeStream:
    """Mode switches: timestamps (N,) float64 seconds, values (N,) integer mode indices."""

    timestamps: np.ndarray
    values: np.ndarray


@dataclass
class IngestReport:
    """What `ingest` wrote and what it had to leave out."""

    path: Path
    frames: int
    gaps: list[tuple[float, float]]  # (last time before, first time after) in the left camera
    dropped: int  # left frames not written
    notes: list[str]
    dropped_by: dict[str, int] = field(default_factory=dict)  # reason -> frames (may overlap)


@dataclass(frozen=True)
class Synchronized:
    """The plan for a run, before any frame is read: which frames are kept, and the signals."""

    left: np.ndarray  # (M,) int64 indices into the left stream
    right: np.ndarray | None  # (M,) int64 indices into the right stream; None for a mono camera
    timestamps: np.ndarray  # (M,) float64 seconds, strictly increasing
    steer: np.ndarray  # (M,) float32 in [0, 1]
    motor: np.ndarray  # (M,) float32 in [0, 1]
    behavioral: np.ndarray  # (M,) uint8
    operation: np.ndarray  # (M,) uint8
    period_s: float  # the left camera's median frame period
    gaps: list[tuple[float, float]]
    dropped_by: dict[str, int]
    dropped: int
    notes: list[str]


def _timestamps(name: str, t: Any) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise IngestError(f"{name}: timestamps must be a non-empty 1-D array, got shape {t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise IngestError(f"{name}: timestamp {t[bad[0]]} at sample {bad[0]} is not finite")
    return t


def _values(name: str, t: np.ndarray, values: Any) -> np.ndarray:
    v = np.asarray(values)
    if v.shape != t.shape:
        raise IngestError(f"{name}: {v.shape[0] if v.ndim else 0} values for {t.size} timestamps")
    return v


def _sort_unique(name: str, t: np.ndarray, notes: list[str]) -> np.ndarray:
    """Indices that put samples in time order, keeping the last of equal timestamps."""
    order = np.argsort(t, kind="stable")
    if (np.diff(t) < 0).any():
        notes.append(f"{name}: timestamps were out of order; sorted")
    ts = t[order]
    last = np.append(ts[1:] != ts[:-1], True)
    if not last.all():
        notes.append(f"{name}: {int((~last).sum())} samples shared a timestamp; the last was kept")
    return order[last]


def _period(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


def _find_gaps(t: np.ndarray, limit: float) -> list[tuple[float, float]]:
    jumps = np.flatnonzero(np.diff(t) > limit)
    return [(float(t[i]), float(t[i + 1])) for i in jumps]


def _gap_notes(what: str, gaps: list[tuple[float, float]], shown: int = 5) -> list[str]:
    notes = [f"{what} from {a:.3f} s to {b:.3f} s ({b - a:.3f} s)" for a, b in gaps[:shown]]
    if len(gaps) > shown:
        notes.append(f"{what}: {len(gaps) - shown} more")
    return notes


def _signal(name: str, stream: SignalStream, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    t = _timestamps(name, stream.timestamps)
    v = _values(name, t, stream.values).astype(np.float64)
    nan = np.isnan(v)
    if nan.all():
        raise IngestError(f"{name}: every value is NaN")
    if nan.any():
        notes.append(f"{name}: {int(nan.sum())} NaN samples ignored")
        t, v = t[~nan], v[~nan]
    out = np.flatnonzero((v < 0) | (v > 1))
    if out.size:
        raise IngestError(
            f"{name}: value {v[out[0]]:g} at sample {out[0]} is outside [0, 1] "
            f"({out.size} such samples); the importer must map its range onto [0, 1]"
        )
    keep = _sort_unique(name, t, notes)
    return t[keep], v[keep]


def _modes(
    name: str, stream: ModeStream, n_names: int, notes: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    t = _timestamps(name, stream.timestamps)
    v = _values(name, t, stream.values)
    if v.dtype.kind not in "iub" and not (v.dtype.kind == "f" and np.all(v == np.round(v))):
        raise IngestError(f"{name}: mode values must be integers, got {v.dtype}")
    v = v.astype(np.int64)
    out = np.flatnonzero((v < 0) | (v >= n_names))
    if out.size:
        raise IngestError(
            f"{name}: mode index {v[out[0]]} at sample {out[0]} is outside 0..{n_names - 1}"
        )
    keep = _sort_unique(name, t, notes)
    return t[keep], v[keep]


def _interpolate(
    st: np.ndarray, sv: np.ndarray, t: np.ndarray, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """Values at times t, and a mask of the times the signal covers.

    A time is covered when a sample lies within tol on both sides (interpolated), or when it
    lies beyond the signal's first or last sample by at most one sample period (the signal's
    median period) and tol: the edge sample's value is held there. So a frame 0.5 ms before a
    30 Hz signal starts is kept, while a frame before a signal that starts seconds late is not.
    """
    before = np.searchsorted(st, t, side="right") - 1  # last sample at or before t
    after = np.searchsorted(st, t, side="left")  # first sample at or after t
    ok = (before >= 0) & (after < st.size)
    ok[ok] &= (t[ok] - st[before[ok]] <= tol) & (st[after[ok]] - t[ok] <= tol)
    reach = min(_period(st), tol)  # how far past an end a value is held
    ok |= (t < st[0]) & (st[0] - t <= reach)
    ok |= (t > st[-1]) & (t - st[-1] <= reach)
    return np.interp(t, st, sv), ok  # np.interp holds the end values beyond the ends


def _hold(st: np.ndarray, sv: np.ndarray, t: np.ndarray, default: int) -> np.ndarray:
    """The last value at or before each time; `default` before the first sample."""
    i = np.searchsorted(st, t, side="right") - 1
    return np.where(i >= 0, sv[np.maximum(i, 0)], default).astype(np.uint8)


def _nearest(st: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the sample nearest each time (the earlier on a tie), and the distance."""
    after = np.clip(np.searchsorted(st, t, side="left"), 0, st.size - 1)
    before = np.clip(after - 1, 0, st.size - 1)
    pick = np.where(np.abs(st[before] - t) <= np.abs(st[after] - t), before, after)
    return pick, np.abs(st[pick] - t)


def _drop(reason: str, bad: np.ndarray, keep: np.ndarray, by: dict[str, int]) -> None:
    if bad.any():
        by[reason] = int(bad.sum())
        keep &= ~bad


def synchronize(
    left_t: np.ndarray,
    right_t: np.ndarray | None,
    steer: SignalStream,
    motor: SignalStream,
    behavioral: ModeStream | None = None,
    operation: ModeStream | None = None,
    *,
    default_behavioral: int = 0,
    default_operation: int = 0,
    gap_factor: float = 2.0,
) -> Synchronized:
    """Plan a run from stream timestamps and values alone (no frame is read)."""
    _check_options(gap_factor, default_behavioral, default_operation)
    notes: list[str] = []
    lt_all = _timestamps("left", left_t)
    left = _sort_unique_first(lt_all, notes)
    t = lt_all[left]
    if t.size < MIN_RUN_FRAMES:
        raise IngestError(f"left: a run needs at least {MIN_RUN_FRAMES} frames with distinct "
                          "timestamps")
    period = _period(t)
    gaps = _find_gaps(t, gap_factor * period)
    notes += _gap_notes("left: gap", gaps)
    keep = np.ones(t.size, bool)
    by: dict[str, int] = {}
    if lt_all.size > left.size:
        by["duplicate left timestamp"] = int(lt_all.size - left.size)
    values = {
        name: _sync_signal(name, stream, t, gap_factor, period, keep, by, notes)
        for name, stream in (("steer", steer), ("motor", motor))
    }
    right = None if right_t is None else _sync_right(right_t, t, gap_factor, period, keep, by)
    if right is None:
        notes.append("mono camera: the left frame fills both sides")
    elif keep.any():
        dt = np.abs(np.asarray(right_t, np.float64)[right] - t)[keep]
        notes.append(f"right: matched by nearest timestamp, offset median "
                     f"{np.median(dt) * 1e3:.1f} ms, max {dt.max() * 1e3:.1f} ms")
    b = _sync_modes("behavioral", behavioral, t, default_behavioral, BEHAVIORAL_NAMES, notes)
    o = _sync_modes("operation", operation, t, default_operation, OPERATION_NAMES, notes)
    if not keep.any():
        raise IngestError(
            f"no frame could be synchronized ({'; '.join(by)}); check that all streams share one "
            f"clock and unit: left spans {t[0]:.3f}..{t[-1]:.3f} s, steer "
            f"{np.min(steer.timestamps):.3f}..{np.max(steer.timestamps):.3f} s"
        )
    notes += [f"dropped {n} frame(s): {reason}" for reason, n in by.items()]
    return Synchronized(
        left=left[keep].astype(np.int64),
        right=None if right is None else right[keep].astype(np.int64),
        timestamps=t[keep],
        steer=values["steer"][keep].astype(np.float32),
        motor=values["motor"][keep].astype(np.float32),
        behavioral=b[keep],
        operation=o[keep],
        period_s=period,
        gaps=gaps,
        dropped_by=by,
        dropped=int(lt_all.size - keep.sum()),
        notes=notes,
    )


def _check_options(gap_factor: float, default_behavioral: int, default_operation: int) -> None:
    if not gap_factor > 1:
        raise IngestError(f"gap_factor must be > 1 (a multiple of the frame period), "
                          f"not {gap_factor}")
    for name, value, n in (("default_behavioral", default_behavioral, len(BEHAVIORAL_NAMES)),
                           ("default_operation", default_operation, len(OPERATION_NAMES))):
        if not 0 <= value < n:
            raise IngestError(f"{name} must be in 0..{n - 1}, not {value}")


def _sync_signal(
    name: str, stream: SignalStream, t: np.ndarray, gap_factor: float, period: float,
    keep: np.ndarray, by: dict[str, int], notes: list[str],
) -> np.ndarray:
    """Interpolate one signal onto t; frames without bracketing samples are marked dropped.

    The tolerance is gap_factor periods of the slower of the camera and the signal, so a 10 Hz
    signal under a 30 Hz camera is interpolated between its samples, not dropped between them.
    """
    st, sv = _signal(name, stream, notes)
    tol = gap_factor * max(period, _period(st))
    if _period(st) > 5 * period:
        notes.append(f"{name}: one sample every {_period(st):.3f} s (median) against the "
                     f"camera's {period:.3f} s; values between samples are interpolated guesses")
    values, ok = _interpolate(st, sv, t, tol)
    _drop(f"no {name} sample within {tol:.3f} s on both sides", ~ok, keep, by)
    # a hole in the signal matters where frames fall into it (not where the camera paused too)
    holes = [(a, b) for a, b in _find_gaps(st, tol) if ((t > a) & (t < b)).any()]
    notes += _gap_notes(f"{name}: no samples", holes)
    return values


def _sync_right(
    right_t: np.ndarray, t: np.ndarray, gap_factor: float, period: float,
    keep: np.ndarray, by: dict[str, int],
) -> np.ndarray:
    """Indices of the right frames nearest to t; a frame farther than the tolerance is dropped.

    The tolerance is gap_factor / 2 periods (one period by default): any farther and the two
    images no longer show the same moment.
    """
    rt = _timestamps("right", right_t)
    order = np.argsort(rt, kind="stable")
    tol = gap_factor / 2 * max(period, _period(rt[order]))
    pick, dt = _nearest(rt[order], t)
    _drop(f"no right frame within {tol:.3f} s", dt > tol, keep, by)
    return order[pick]


def _sync_modes(
    name: str, stream: ModeStream | None, t: np.ndarray, default: int,
    names: tuple[str, ...], notes: list[str],
) -> np.ndarray:
    if stream is None:
        notes.append(f"{name}: no stream; every frame is {names[default]}")
        return np.full(t.size, default, np.uint8)
    mt, mv = _modes(name, stream, len(names), notes)
    if mt[0] > t[0]:
        notes.append(f"{name}: frames before {mt[0]:.3f} s are {names[default]} (the default)")
    return _hold(mt, mv, t, default)


def _sort_unique_first(t: np.ndarray, notes: list[str]) -> np.ndarray:
    """Frame indices in time order, keeping the first frame of equal timestamps."""
    order = np.argsort(t, kind="stable")
    if (np.diff(t) < 0).any():
        notes.append("left: timestamps were out of order; sorted")
    ts = t[order]
    first = np.insert(ts[1:] != ts[:-1], 0, True)
    return order[first]


def fit_frame(
    image: np.ndarray, size: tuple[int, int]
) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """An HxWx3 frame at `size` (height, width), and the crop (top, left, height, width) used.

    Centre crop to the target aspect, then resize: a plain resize would squash the scene (a
    DonkeyCar's 4:3 frame into 94x168 is 25% flatter), and a network, or a trajectory projected
    with the camera's intrinsics, sees distorted geometry. The crop keeps the pixels square, and
    the intrinsics follow from the crop and one scale (recorded in the run's attributes).
    """
    H, W = image.shape[:2]
    h, w = size
    if (H, W) == (h, w):
        return image, (0, 0, H, W)
    if H * w > W * h:  # taller than the target: trim top and bottom
        ch, cw = max(1, round(W * h / w)), W
    else:  # wider: trim the sides
        ch, cw = H, max(1, round(H * w / h))
    top, left = (H - ch) // 2, (W - cw) // 2
    crop = np.ascontiguousarray(image[top : top + ch, left : left + cw])
    out = Image.fromarray(crop).resize((w, h), Image.Resampling.BILINEAR)
    return np.asarray(out), (top, left, ch, cw)


def _check_frame(camera: str, i: int, image: Any) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise IngestError(
            f"{camera} frame {i}: expected an HxWx3 uint8 RGB image, got {img.dtype} {img.shape}"
        )
    return img


def _check_attrs(attrs: Mapping[str, Any]) -> None:
    for key, value in attrs.items():
        if not isinstance(value, (str, int, float, list, tuple, dict, np.generic, np.ndarray)):
            raise IngestError(
                f"attribute {key!r}: {type(value).__name__} cannot be stored; use a string, "
                "number, list or dict"
            )


class _Frames:
    """Reads, checks and fits frames; remembers each camera's source sizes for the attributes."""

    def __init__(self, size: tuple[int, int]) -> None:
        self.size = size
        self.resized: dict[str, dict[str, Any]] = {}

    def read(self, camera: str, stream: FrameStream, i: int) -> np.ndarray:
        try:
            raw = stream.get(i)
        except Exception as e:  # an importer's reader: any failure names the frame
            raise IngestError(f"{camera} frame {i} could not be read: {e}") from e
        src = _check_frame(camera, i, raw)
        img, crop = fit_frame(src, self.size)
        if src.shape[:2] != self.size and camera not in self.resized:
            top, left, ch, cw = crop
            self.resized[camera] = {
                "from": list(src.shape[:2]), "to": list(self.size),
                "crop": [top, left, ch, cw], "scale": self.size[0] / ch, "method": RESIZE_METHOD,
            }
        return img


def ingest(
    out: str | os.PathLike[str],
    *,
    left: FrameStream,
    right: FrameStream | None = None,
    steer: SignalStream,
    motor: SignalStream,
    behavioral: ModeStream | None = None,
    operation: ModeStream | None = None,
    default_behavioral: int = 0,
    default_operation: int = 0,
    size: tuple[int, int] = (94, 168),
    gap_factor: float = 2.0,
    source: str = "",
    attrs: Mapping[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
    encoding: Encoding = "jpeg",
    datasets: Mapping[str, np.ndarray] | None = None,
) -> IngestReport:
    """Synchronize the streams onto the left camera's timestamps and write one run at `out`.

    right=None means a mono camera: the left frame fills both sides (attribute stereo=False).
    Frames of another size are fitted to `size` by `fit_frame`. `datasets` are stored as they
    are (e.g. 'sensors/gps'). `progress(done, total)` is called after each frame. The run is
    written through `RunWriter`, so on any error nothing appears under `out`.
    """
    out = Path(out)
    if out.exists():
        raise IngestError(f"{out} exists; runs are never overwritten, pick a new name")
    h, w = size
    if h < 1 or w < 1:
        raise IngestError(f"size must be (height, width) in pixels, not {size}")
    _check_attrs(attrs or {})
    plan = synchronize(
        left.timestamps, None if right is None else right.timestamps, steer, motor,
        behavioral, operation, default_behavioral=default_behavioral,
        default_operation=default_operation, gap_factor=gap_factor,
    )
    frames = _Frames(size)
    total = plan.timestamps.size
    rate = round(1.0 / plan.period_s, 6)
    with RunWriter(out, height=h, width=w, encoding=encoding, frame_rate=rate, source=source,
                   attrs=attrs) as writer:
        for k in range(total):
            img_l = frames.read("left", left, int(plan.left[k]))
            img_r = img_l if right is None or plan.right is None else \
                frames.read("right", right, int(plan.right[k]))
            writer.append(
                img_l, img_r, timestamp=float(plan.timestamps[k]), steer=float(plan.steer[k]),
                motor=float(plan.motor[k]), behavioral=int(plan.behavioral[k]),
                operation=int(plan.operation[k]),
            )
            if progress is not None:
                progress(k + 1, total)
        for name, data in (datasets or {}).items():
            writer.add_dataset(name, data)
        notes = plan.notes + [f"{cam} frames {r['from'][0]}x{r['from'][1]} fitted to {h}x{w}: "
                              f"{RESIZE_METHOD}" for cam, r in frames.resized.items()]
        writer.set_attrs(stereo=right is not None, ingest={
            "version": INGEST_VERSION, "gap_factor": gap_factor, "period_s": plan.period_s,
            "gaps": [list(g) for g in plan.gaps], "dropped": plan.dropped,
            "dropped_by": plan.dropped_by, "resize": frames.resized,
            "signals": "linear interpolation onto the left camera's timestamps",
            "right": "nearest timestamp" if right is not None else "mono: left fills both sides",
            "modes": "held from the last value",
        })
    return IngestReport(out, total, plan.gaps, plan.dropped, notes, plan.dropped_by)


__all__ = [
    "FrameStream",
    "IngestError",
    "IngestReport",
    "ModeStream",
    "SignalStream",
    "Synchronized",
    "fit_frame",
    "ingest",
    "synchronize",
]
