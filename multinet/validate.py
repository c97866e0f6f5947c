"""Check a run file against format v1 and say, in words, everything that is wrong with it.

Validation never stops at the first problem: a person fixing an importer wants the whole list.
Each message names the dataset, what was expected, and what was found. The layout (links,
attributes, shapes, types, lengths, limits) is checked by `multinet.run_layout`, the same check
the reader makes; this module adds the values (NaN, ranges, order, JPEG markers). A file whose
storage or links leave it gets only those problems: nothing else in it is read.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import simplejpeg

from multinet.run_layout import (
    SIGNALS,
    Layout,
    check_layout,
    max_jpeg_bytes,
    offset_problems,
    value_problems,
)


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
    except (RecursionError, MemoryError) as e:  # a hostile file's doing; say so, do not crash
        return [f"the file exhausts the reader ({type(e).__name__}); it is not a valid run"]


def _check_file(f: h5py.File) -> list[str]:
    """Layout problems and value problems, in file order (root, cameras, signals, lengths)."""
    layout = check_layout(f)
    if any(p.endswith("a reader accepts") for p in layout.problems):
        return layout.problems  # sizes too large to read: the values are not looked at
    problems = []
    for section, found in layout.sections.items():
        problems += found
        if section not in layout.ok:
            continue
        if section in SIGNALS:
            problems += _check_values(section, f[section], layout)
        elif section.startswith("camera/") and layout.encoding == "jpeg":
            problems += _check_jpeg(f, section, layout)
    return problems


def _check_jpeg(f: h5py.File, key: str, layout: Layout) -> list[str]:
    ds, offsets = f[key], f[f"{key}_offsets"][...]
    found = offset_problems(key, offsets, ds.shape[0], max_jpeg_bytes(layout.height, layout.width))
    return found or _check_jpeg_markers(key, ds, offsets, (layout.height, layout.width))


def _check_jpeg_markers(
    key: str, ds: h5py.Dataset, offsets: np.ndarray, size: tuple[int, int]
) -> list[str]:
    """Every frame must start with JPEG's SOI marker and end with EOI (cheap, catches cut
    bytes), and its header must declare the run's frame size (a 300 MB decode hides in a few
    KB of JPEG; the reader refuses such a frame, validate names it)."""
    starts, ends = offsets[:-1], offsets[1:]
    ok = np.empty(starts.size, bool)
    sized = np.ones(starts.size, bool)
    step = 1 << 25  # read the stream 32 MiB at a time: an hour of driving is gigabytes
    i = 0
    while i < starts.size:
        j = max(i + 1, int(np.searchsorted(ends, starts[i] + step, side="right")))
        base = int(starts[i])
        stream = ds[base : int(ends[j - 1])]
        s, e = starts[i:j] - base, ends[i:j] - base
        ok[i:j] = (stream[s] == 0xFF) & (stream[s + 1] == 0xD8)
        ok[i:j] &= (stream[e - 2] == 0xFF) & (stream[e - 1] == 0xD9)
        for k in range(i, j):
            sized[k] = _jpeg_size(stream[s[k - i] : e[k - i]]) == size
        i = j
    problems = []
    if (~ok).any():
        problems.append(_frames(key, ~ok, "are not complete JPEG images"))
    if (ok & ~sized).any():
        problems.append(_frames(
            key, ok & ~sized, f"are not {size[0]}x{size[1]} JPEG images (the /camera size)"
        ))
    return problems


def _jpeg_size(data: np.ndarray) -> tuple[int, int] | None:
    """(height, width) from a JPEG header, without decoding; None when there is no header."""
    try:
        h, w, *_ = simplejpeg.decode_jpeg_header(data.tobytes())
    except ValueError:
        return None
    return h, w


def _frames(key: str, mask: np.ndarray, what: str) -> str:
    bad = np.flatnonzero(mask).tolist()
    shown = ", ".join(map(str, bad[:5])) + (" ..." if len(bad) > 5 else "")
    return f"/{key}: {len(bad)} frame(s) {what} (frames {shown})"


def _check_values(key: str, ds: h5py.Dataset, layout: Layout) -> list[str]:
    return value_problems(key, ds[...], layout.names)
