"""Check a run file against format v1 and say, in words, everything that is wrong with it.

Validation never stops at the first problem: a person fixing an importer wants the whole list.
Each message names the dataset, what was expected, and what was found.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from multinet.runs import FORMAT_NAME, FORMAT_VERSION

_SIGNALS = {
    "camera/timestamp": "f",
    "control/steer": "f",
    "control/motor": "f",
    "mode/behavioral": "u",
    "mode/operation": "u",
}


def validate(path: str | os.PathLike[str]) -> list[str]:
    """Every problem with the run file at `path`; an empty list means it is a valid run."""
    p = Path(path)
    if not p.is_file():
        return [f"no such file: {p}"]
    if not h5py.is_hdf5(p):
        return ["not an HDF5 file (wrong file, or its header is damaged)"]
    try:
        with h5py.File(p, "r") as f:
            return _check_file(f)
    except (OSError, RuntimeError, KeyError, ValueError) as e:
        return [f"unreadable or truncated HDF5 file: {e}"]


def _check_file(f: h5py.File) -> list[str]:
    problems = _check_attrs(f)
    lengths: dict[str, int] = {}
    problems += _check_cameras(f, lengths)
    for key, kind in _SIGNALS.items():
        if key not in f:
            problems.append(f"missing dataset /{key}")
            continue
        ds = f[key]
        if ds.ndim != 1:
            problems.append(f"/{key}: expected 1-D, found shape {ds.shape}")
            continue
        if ds.dtype.kind != kind:
            problems.append(
                f"/{key}: expected {'float' if kind == 'f' else 'unsigned int'}, found {ds.dtype}"
            )
            continue
        lengths[key] = ds.shape[0]
        problems += _check_values(key, ds)
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"/{k}: {n}" for k, n in lengths.items())
        problems.append(f"lengths disagree: {detail}")
    if lengths and max(lengths.values()) == 0:
        problems.append("the run has no frames")
    stated, agreed = f.attrs.get("n_frames"), set(lengths.values())
    if stated is not None and len(agreed) == 1 and int(stated) not in agreed:
        problems.append(
            f"root attribute n_frames is {stated}, the datasets hold "
            f"{next(iter(lengths.values()))} frames"
        )
    return problems


def _check_attrs(f: h5py.File) -> list[str]:
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT_NAME:
        return [f"root attribute format is {fmt!r}, expected {FORMAT_NAME!r}"]
    version = f.attrs.get("format_version")
    version = version.item() if isinstance(version, np.generic) else version
    if not isinstance(version, int) or version != FORMAT_VERSION:
        return [f"format_version is {version!r}, this reader supports {FORMAT_VERSION}"]
    problems = []
    for name in ("run_id", "frame_rate"):
        if name not in f.attrs:
            problems.append(f"missing root attribute {name}")
    rate = f.attrs.get("frame_rate")
    if rate is not None and not float(rate) > 0:
        problems.append(f"frame_rate must be positive, found {rate}")
    return problems


def _check_cameras(f: h5py.File, lengths: dict[str, int]) -> list[str]:
    if "camera" not in f:
        return ["missing group /camera"]
    attrs = f["camera"].attrs
    enc = attrs.get("encoding")
    if isinstance(enc, bytes):
        enc = enc.decode()
    if enc not in ("jpeg", "raw"):
        return [f"/camera: attribute encoding is {enc!r}, expected 'jpeg' or 'raw'"]
    h, w = attrs.get("height"), attrs.get("width")
    if not isinstance(h, (int, np.integer)) or not isinstance(w, (int, np.integer)):
        return [f"/camera: attributes height and width must be integers, found {h} and {w}"]
    problems = []
    for cam in ("left", "right"):
        key = f"camera/{cam}"
        if key not in f:
            problems.append(f"missing dataset /{key}")
            continue
        ds = f[key]
        if enc == "raw":
            if ds.dtype != np.uint8 or ds.shape[1:] != (h, w, 3):
                problems.append(
                    f"/{key}: expected uint8 (N, {h}, {w}, 3), found {ds.dtype} {ds.shape}"
                )
                continue
            lengths[key] = ds.shape[0]
            continue
        if ds.dtype != np.uint8 or ds.ndim != 1:
            problems.append(
                f"/{key}: expected a 1-D uint8 JPEG byte stream, found {ds.dtype} {ds.shape}"
            )
            continue
        if f"{key}_offsets" not in f:
            problems.append(f"missing dataset /{key}_offsets")
            continue
        offsets = f[f"{key}_offsets"][...]
        found = _check_offsets(key, offsets, ds.shape[0])
        if not found:
            found = _check_jpeg_markers(key, ds, offsets)
        problems += found
        lengths[key] = max(offsets.shape[0] - 1, 0)
    return problems


def _check_offsets(key: str, offsets: np.ndarray, size: int) -> list[str]:
    if offsets.ndim != 1 or offsets.dtype.kind not in "iu" or offsets.shape[0] < 1:
        return [f"/{key}_offsets: expected 1-D integers, found {offsets.dtype} {offsets.shape}"]
    if offsets[0] != 0 or (np.diff(offsets) <= 0).any():
        return [f"/{key}_offsets: offsets must start at 0 and increase"]
    if offsets[-1] != size:
        return [
            f"/{key}: the byte stream holds {size} bytes, the offsets end at {offsets[-1]} "
            "(truncated or padded)"
        ]
    return []


def _check_jpeg_markers(key: str, ds: h5py.Dataset, offsets: np.ndarray) -> list[str]:
    """Every frame must start with JPEG's SOI marker and end with EOI: cheap, catches cut bytes."""
    starts, ends = offsets[:-1], offsets[1:]
    ok = np.empty(starts.size, bool)
    step = 1 << 25  # read the stream 32 MiB at a time: an hour of driving is gigabytes
    i = 0
    while i < starts.size:
        j = max(i + 1, int(np.searchsorted(ends, starts[i] + step, side="right")))
        base = int(starts[i])
        stream = ds[base : int(ends[j - 1])]
        s, e = starts[i:j] - base, ends[i:j] - base
        ok[i:j] = (stream[s] == 0xFF) & (stream[s + 1] == 0xD8)
        ok[i:j] &= (stream[e - 2] == 0xFF) & (stream[e - 1] == 0xD9)
        i = j
    bad = np.flatnonzero(~ok).tolist()
    if not bad:
        return []
    shown = ", ".join(map(str, bad[:5])) + (" ..." if len(bad) > 5 else "")
    return [f"/{key}: {len(bad)} frame(s) are not complete JPEG images (frames {shown})"]


def _count_names(names: object) -> int | None:
    try:
        parsed = json.loads(names)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return len(parsed) if isinstance(parsed, list) else None


def _first(mask: np.ndarray) -> str:
    idx = np.flatnonzero(mask)
    return f"{idx.size} frame(s), first at frame {idx[0]}"


def _check_values(key: str, ds: h5py.Dataset) -> list[str]:
    values = ds[...]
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
    if key.startswith("mode/"):
        names = ds.attrs.get("names")
        if names is None:
            problems.append(f"/{key}: missing attribute names")
        elif not isinstance(n := _count_names(names), int):
            problems.append(f"/{key}: attribute names must be a JSON list, found {names!r}")
        else:
            out = values >= n
            if out.any():
                problems.append(f"/{key}: mode index >= {n} (the number of names) in {_first(out)}")
    return problems
