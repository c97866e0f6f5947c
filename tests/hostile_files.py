"""Hostile run files built with plain h5py, shared by the unit tests of the reader and validate
and the integration tests of the server and the CLI (tests/integration/test_hostile_server.py).

Each `edit` takes the open file and its folder and turns a valid run into one hostile form.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from multinet.runs import encode_jpeg

SECRET = b"SECRET-OUTSIDE-BYTES-" * 40
Edit = Callable[[h5py.File, Path], None]


def write_plain(
    path: Path, n: int = 3, edit: Edit | None = None, userblock: int = 0,
    outside: Path | None = None,
) -> Path:
    """A valid JPEG run written with plain h5py (docs/FORMAT.md), then changed by `edit`, which
    writes the files it points at into `outside` (default: beside the run)."""
    jpegs = [encode_jpeg(np.full((94, 168, 3), 30 * i, np.uint8)) for i in range(n)]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in jpegs])]).astype(np.int64)
    extra = {"userblock_size": userblock} if userblock else {}
    with h5py.File(path, "w", libver=("v110", "v110"), **extra) as f:
        f.attrs.update({"format": "multinet-run", "format_version": 1, "run_id": path.stem,
                        "frame_rate": 30.0, "source": "hostile test"})
        cam = f.create_group("camera")
        cam.attrs.update({"encoding": "jpeg", "height": 94, "width": 168})
        for side in ("left", "right"):
            cam[side] = np.frombuffer(b"".join(jpegs), np.uint8)
            cam[f"{side}_offsets"] = offsets
        cam["timestamp"] = np.arange(n) / 30.0
        f["control/steer"] = np.full(n, 0.5, np.float32)
        f["control/motor"] = np.full(n, 0.5, np.float32)
        f["mode/behavioral"] = np.zeros(n, np.uint8)
        f["mode/operation"] = np.zeros(n, np.uint8)
        f["mode/behavioral"].attrs["names"] = json.dumps(["direct", "follow", "furtive"])
        f["mode/operation"].attrs["names"] = json.dumps(["expert", "autonomous", "correctional"])
        if edit is not None:
            (outside or path.parent).mkdir(parents=True, exist_ok=True)
            edit(f, outside or path.parent)
    return path


def _secret_file(folder: Path) -> Path:
    path = folder / "private.txt"
    path.write_bytes(SECRET)
    return path


def external_storage(f: h5py.File, folder: Path) -> None:
    """The issue's reproduction: frame 0 is a JPEG SOI, a file outside, and an EOI."""
    (folder / "soi.bin").write_bytes(b"\xff\xd8")
    (folder / "eoi.bin").write_bytes(b"\xff\xd9")
    secret = _secret_file(folder)
    parts = [(str(folder / "soi.bin"), 0, 2), (str(secret), 0, len(SECRET)),
             (str(folder / "eoi.bin"), 0, 2)]
    size = sum(p[2] for p in parts)
    del f["camera/left"], f["camera/left_offsets"]
    f.create_dataset("camera/left", shape=(size,), dtype=np.uint8, external=parts)
    f["camera/left_offsets"] = np.array([0, size], np.int64)
    for key in ("camera/timestamp", "control/steer", "control/motor", "mode/behavioral",
                "mode/operation", "camera/right", "camera/right_offsets"):
        data = f[key][...]
        attrs = dict(f[key].attrs)
        del f[key]
        f[key] = data[:1] if "right" not in key else data
        f[key].attrs.update(attrs)
    del f["camera/right"], f["camera/right_offsets"]
    f["camera/right"] = h5py.SoftLink("/camera/left")  # looks like a stereo pair
    f["camera/right_offsets"] = h5py.SoftLink("/camera/left_offsets")


def _outside_stream(folder: Path) -> tuple[Path, int]:
    """Another HDF5 file holding the secret as a uint8 stream."""
    other = folder / "other.h5"
    with h5py.File(other, "w") as g:
        g["stream"] = np.frombuffer(SECRET, np.uint8)
    return other, len(SECRET)


def external_link(f: h5py.File, folder: Path) -> None:
    other, size = _outside_stream(folder)
    del f["camera/left"]
    f["camera/left"] = h5py.ExternalLink(str(other), "/stream")


def virtual_dataset(f: h5py.File, folder: Path) -> None:
    other, size = _outside_stream(folder)
    layout = h5py.VirtualLayout(shape=(f["camera/left"].shape[0],), dtype=np.uint8)
    layout[:size] = h5py.VirtualSource(str(other), "stream", shape=(size,))
    del f["camera/left"]
    f.create_virtual_dataset("camera/left", layout)


def soft_link(f: h5py.File, folder: Path) -> None:
    del f["camera/right"]
    f["camera/right"] = h5py.SoftLink("/camera/left")


def root_attr(value: object) -> Edit:
    def edit(f: h5py.File, folder: Path) -> None:
        f.attrs["car"] = value

    return edit


def replace(key: str, data: object) -> Edit:
    def edit(f: h5py.File, folder: Path) -> None:
        attrs = dict(f[key].attrs)
        del f[key]
        f[key] = data
        f[key].attrs.update(attrs)

    return edit


def huge_timestamps(f: h5py.File, folder: Path) -> None:
    """10^12 timestamps declared: a few bytes on disk, a MemoryError for whoever reads them."""
    del f["camera/timestamp"]
    f.create_dataset("camera/timestamp", shape=(10**12,), maxshape=(None,), dtype=np.float64,
                     chunks=(4096,))
