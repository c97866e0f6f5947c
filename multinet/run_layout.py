"""The layout of a run file, format v1, checked from metadata alone (docs/FORMAT.md).

The reader (`multinet.runs.Run`) and `multinet-view validate` share this one check, so a file
that validate passes opens, and a file the reader refuses is refused with the sentence validate
prints. Only metadata is read here (links, attributes, shapes, types, chunk sizes), never the
data, so the check costs the same for a 10-frame and a 10-hour run, and a file that declares
10^12 timestamps is refused before anything tries to hold them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import h5py
import numpy as np

from multinet.h5_safety import (
    InvalidJsonError,
    UnsafeFileError,
    outside_references,
    parse_json,
    read_attr,
)

FORMAT_NAME = "multinet-run"
FORMAT_VERSION = 1
CAMERAS = ("left", "right")
SIGNALS = {  # dataset -> dtype kind
    "camera/timestamp": "f",
    "control/steer": "f",
    "control/motor": "f",
    "mode/behavioral": "u",
    "mode/operation": "u",
}
MAX_FRAMES = 10_000_000  # 92 hours at 30 Hz; a whole signal is then 80 MB, still loadable
MAX_SIDE = 8192  # pixels, either side of a frame
MAX_FRAME_PIXELS = 4096 * 4096  # a decoded frame stays under 50 MB
MAX_MODES = 255  # mode indices are uint8
MAX_ROOT_ATTRS = 256  # a simulated run has 14, an imported one a few more
MAX_ROOT_ATTR_BYTES = 4 << 20
MAX_NAME_CHARS = 64
MIN_JPEG_BYTES = 4  # a JPEG frame holds at least its SOI and EOI markers


def max_jpeg_bytes(height: int, width: int) -> int:
    """The most bytes one stored JPEG frame may take: more than raw pixels is not a photograph."""
    return 3 * height * width + (1 << 20)


@dataclass
class Layout:
    """What the metadata of a run file says, and every problem found in it."""

    problems: list[str] = field(default_factory=list)
    encoding: str = ""
    height: int = 0
    width: int = 0
    n_frames: int = 0
    lengths: dict[str, int] = field(default_factory=dict)
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)  # mode dataset -> names
    attrs: dict[str, Any] = field(default_factory=dict)  # root attributes, JSON decoded
    ok: set[str] = field(default_factory=set)  # datasets whose values may be read
    sections: dict[str, list[str]] = field(default_factory=dict)  # problems by where, in order

    def add(self, section: str, problems: list[str]) -> None:
        """Problems found in one part of the file (`file`, a dataset, `lengths`)."""
        self.sections.setdefault(section, []).extend(problems)
        self.problems.extend(problems)


def check_layout(f: h5py.File) -> Layout:
    """Every layout problem of an open run file; the data itself is not read.

    A file with a link or storage outside itself gets only those problems: nothing else in it is
    looked at, since looking would follow them.
    """
    layout = Layout()
    layout.add("file", outside_references(f))
    if layout.problems:
        return layout
    layout.add("file", format_problems(f))
    if layout.problems:
        return layout
    layout.add("file", _check_root(f, layout))
    _check_cameras(f, layout)
    for key, kind in SIGNALS.items():
        layout.add(key, _check_signal(f, key, kind, layout))
    layout.add("lengths", _check_lengths(f, layout))
    return layout


def attr(obj: h5py.HLObject, name: str, default: Any = None) -> Any:
    """An attribute read with limits (`h5_safety.read_attr`), `default` when absent."""
    if name not in obj.attrs:
        return default
    return read_attr(obj.attrs, name)


def format_problems(f: h5py.File) -> list[str]:
    """The `format` and `format_version` root attributes; anything else is moot when wrong."""
    try:
        fmt, version = attr(f, "format"), attr(f, "format_version")
    except UnsafeFileError as e:
        return [f"root {e}"]
    if fmt != FORMAT_NAME:
        return [f"root attribute format is {fmt!r}, expected {FORMAT_NAME!r}"]
    if not isinstance(version, int) or isinstance(version, bool) or version != FORMAT_VERSION:
        return [f"format_version is {version!r}, this reader supports {FORMAT_VERSION}"]
    return []


def root_attrs(f: h5py.File) -> dict[str, Any]:
    """Every root attribute, JSON text decoded with limits; raises UnsafeFileError.

    At most MAX_ROOT_ATTRS of them and MAX_ROOT_ATTR_BYTES in all: the API sends them whole.
    """
    if len(f.attrs) > MAX_ROOT_ATTRS:
        raise UnsafeFileError(
            f"{len(f.attrs)} root attributes, more than the {MAX_ROOT_ATTRS} a reader accepts"
        )
    out, total = {}, 0
    for name in f.attrs:
        value = decoded_attr(f.attrs, name, f"root attribute {name!r}")
        total += len(value) if isinstance(value, (str, list)) else 8  # list: of numbers, ~8 B
        if total > MAX_ROOT_ATTR_BYTES:
            raise UnsafeFileError(
                f"root attributes hold more than the {MAX_ROOT_ATTR_BYTES} bytes a reader accepts"
            )
        out[name] = value
    return out


def decoded_attr(attrs: h5py.AttributeManager, name: str, what: str) -> Any:
    """One attribute read with limits; text that looks like JSON is decoded (dicts and lists
    are stored as JSON text), text that merely starts with a bracket stays text."""
    value = read_attr(attrs, name)
    if isinstance(value, str) and value[:1] in "[{":
        try:
            return parse_json(value, what=what)
        except InvalidJsonError:
            pass
    return value


def _check_root(f: h5py.File, layout: Layout) -> list[str]:
    try:
        attrs = layout.attrs = root_attrs(f)
    except UnsafeFileError as e:
        return [str(e)]
    problems = [f"missing root attribute {n}" for n in ("run_id", "frame_rate") if n not in attrs]
    rate = attrs.get("frame_rate")
    if rate is not None and not (isinstance(rate, (int, float)) and rate > 0):
        problems.append(f"frame_rate must be positive, found {_short(rate)}")
    return problems


def _check_cameras(f: h5py.File, layout: Layout) -> None:
    problem = _camera_group_problem(f, layout)
    if problem is not None:
        layout.add("camera", [problem])
        return
    for side in CAMERAS:
        layout.add(f"camera/{side}", _check_camera(f, f"camera/{side}", layout))


def _camera_group_problem(f: h5py.File, layout: Layout) -> str | None:
    if not isinstance(f.get("camera"), h5py.Group):
        return "missing group /camera"
    cam = f["camera"]
    try:
        enc, h, w = attr(cam, "encoding"), attr(cam, "height"), attr(cam, "width")
    except UnsafeFileError as e:
        return f"/camera: {e}"
    if enc not in ("jpeg", "raw"):
        return f"/camera: attribute encoding is {_short(enc)}, expected 'jpeg' or 'raw'"
    if not isinstance(h, int) or not isinstance(w, int) or isinstance(h, bool):
        return f"/camera: attributes height and width must be integers, found {h} and {w}"
    if not (0 < h <= MAX_SIDE and 0 < w <= MAX_SIDE and h * w <= MAX_FRAME_PIXELS):
        return (
            f"/camera: frames of {h}x{w} pixels; a reader accepts 1..{MAX_SIDE} a side and "
            f"{MAX_FRAME_PIXELS} pixels a frame"
        )
    layout.encoding, layout.height, layout.width = enc, h, w
    return None


def _dataset(f: h5py.File, key: str) -> h5py.Dataset | str:
    obj = f.get(key)
    if obj is None:
        return f"missing dataset /{key}"
    if not isinstance(obj, h5py.Dataset):
        return f"/{key}: expected a dataset, found a {type(obj).__name__}"
    return obj


def _check_camera(f: h5py.File, key: str, layout: Layout) -> list[str]:
    ds = _dataset(f, key)
    if isinstance(ds, str):
        return [ds]
    h, w = layout.height, layout.width
    if layout.encoding == "raw":
        if ds.dtype != np.uint8 or ds.ndim != 4 or ds.shape[1:] != (h, w, 3):
            return [f"/{key}: expected uint8 (N, {h}, {w}, 3), found {ds.dtype} {ds.shape}"]
        layout.lengths[key] = ds.shape[0]
        layout.ok.add(key)
        return []
    if ds.dtype != np.uint8 or ds.ndim != 1:
        return [f"/{key}: expected a 1-D uint8 JPEG byte stream, found {ds.dtype} {ds.shape}"]
    off = _dataset(f, f"{key}_offsets")
    if isinstance(off, str):
        return [off]
    if off.ndim != 1 or off.dtype.kind not in "iu" or off.shape[0] < 1:
        return [f"/{key}_offsets: expected 1-D integers, found {off.dtype} {off.shape}"]
    layout.lengths[key] = off.shape[0] - 1
    layout.ok |= {key, f"{key}_offsets"}
    return []


def offset_problems(key: str, offsets: np.ndarray, size: int, max_frame: int) -> list[str]:
    """The values of a JPEG stream's offsets: from 0, increasing, to the stream's end, and no
    frame larger than `max_frame` bytes (a reader would hold it whole), nor smaller than
    MIN_JPEG_BYTES (its markers)."""
    if offsets[0] != 0 or (np.diff(offsets) <= 0).any():
        return [f"/{key}_offsets: offsets must start at 0 and increase"]
    smallest = int(np.diff(offsets).min(initial=MIN_JPEG_BYTES))
    if smallest < MIN_JPEG_BYTES:
        return [
            f"/{key}: a frame of {smallest} byte(s), fewer than the {MIN_JPEG_BYTES} of a JPEG "
            "image's start and end markers"
        ]
    if offsets[-1] != size:
        return [
            f"/{key}: the byte stream holds {size} bytes, the offsets end at {offsets[-1]} "
            "(truncated or padded)"
        ]
    biggest = int(np.diff(offsets).max(initial=0))
    if biggest > max_frame:
        return [f"/{key}: a frame of {biggest} bytes, more than the {max_frame} its size allows"]
    return []


def _check_signal(f: h5py.File, key: str, kind: str, layout: Layout) -> list[str]:
    ds = _dataset(f, key)
    if isinstance(ds, str):
        return [ds]
    if ds.ndim != 1:
        return [f"/{key}: expected 1-D, found shape {ds.shape}"]
    if ds.dtype.kind != kind:
        return [f"/{key}: expected {'float' if kind == 'f' else 'unsigned int'}, found {ds.dtype}"]
    layout.lengths[key] = ds.shape[0]
    if key.startswith("mode/"):
        try:
            layout.names[key] = mode_names(ds, key)
        except UnsafeFileError as e:
            return [str(e)]
    layout.ok.add(key)
    return []


def mode_names(ds: h5py.Dataset, key: str) -> tuple[str, ...]:
    """The `names` attribute of a mode dataset: a JSON list of 1..255 short strings."""
    text = attr(ds, "names")
    if text is None:
        raise UnsafeFileError(f"/{key}: missing attribute names")
    try:
        parsed = parse_json(text, what=f"/{key} attribute names") if isinstance(text, str) else None
    except InvalidJsonError:
        parsed = None
    if not isinstance(parsed, list):
        raise UnsafeFileError(f"/{key}: attribute names must be a JSON list, found {_short(text)}")
    if not 0 < len(parsed) <= MAX_MODES or not all(
        isinstance(n, str) and 0 < len(n) <= MAX_NAME_CHARS for n in parsed
    ):
        raise UnsafeFileError(
            f"/{key}: attribute names must list 1..{MAX_MODES} mode names, each a string of "
            f"1..{MAX_NAME_CHARS} characters, found {_short(text)}"
        )
    return tuple(parsed)


def _check_lengths(f: h5py.File, layout: Layout) -> list[str]:
    lengths = layout.lengths
    problems = []
    if lengths and max(lengths.values()) > MAX_FRAMES:  # first: it is why nothing else is read
        key, n = max(lengths.items(), key=lambda kv: kv[1])
        problems.append(f"/{key}: {n} frames declared, more than the {MAX_FRAMES} a reader accepts")
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"/{k}: {n}" for k, n in lengths.items())
        problems.append(f"lengths disagree: {detail}")
    if lengths and max(lengths.values()) == 0:
        problems.append("the run has no frames")
    agreed = set(lengths.values())
    layout.n_frames = next(iter(agreed)) if len(agreed) == 1 else 0
    try:
        stated = attr(f, "n_frames")
    except UnsafeFileError as e:
        return [*problems, f"root {e}"]
    if stated is not None and len(agreed) == 1 and stated != layout.n_frames:
        problems.append(
            f"root attribute n_frames is {_short(stated)}, the datasets hold "
            f"{layout.n_frames} frames"
        )
    return problems


def _short(value: object, limit: int = 80) -> str:
    """A value for a message: its repr, cut short (a hostile value may be megabytes)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


__all__ = [
    "CAMERAS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MAX_FRAMES",
    "MIN_JPEG_BYTES",
    "Layout",
    "check_layout",
    "decoded_attr",
    "format_problems",
    "max_jpeg_bytes",
    "mode_names",
    "offset_problems",
    "root_attrs",
    "value_problems",
]


def _first(mask: np.ndarray) -> str:
    idx = np.flatnonzero(mask)
    return f"{idx.size} frame(s), first at frame {idx[0]}"


def value_problems(
    key: str, values: np.ndarray, names: Mapping[str, tuple[str, ...]]
) -> list[str]:
    """What is wrong with a signal's values (NaN, order, range, mode indices): the one check
    `validate` and the runs list (`Run.value_problems`) share, so no run lists as readable
    that `validate` rejects for its signals."""
    problems = []
    if values.dtype.kind == "f" and np.isnan(values).any():
        problems.append(f"/{key}: NaN in {_first(np.isnan(values))}")
    if key == "camera/timestamp" and values.size > 1:
        bad = ~(np.diff(values) > 0)
        if bad.any():
            problems.append(f"/{key}: timestamps not strictly increasing in {_first(bad)}")
    if key.startswith("control/"):
        out = (values < 0) | (values > 1)
        if out.any():
            problems.append(
                f"/{key}: values outside [0, 1] in {_first(out)} "
                f"(range seen {np.nanmin(values):.3f}..{np.nanmax(values):.3f})"
            )
    if key in names:  # the modes' names (Layout.names)
        n = len(names[key])
        out = values >= n
        if out.any():
            problems.append(f"/{key}: mode index >= {n} (the number of names) in {_first(out)}")
    return problems
