"""Salvaging the frames of a run whose writer died: a partial file becomes a valid run.

`RunWriter` writes a run under a hidden `.partial` name and publishes it on close. A process
killed with SIGKILL (or a power cut) never closes it, and the run it was recording, a live
drive of minutes, is lost though most of its frames are on disk. `recover_partial` reads what
the partial file holds, keeps the whole frames (every per-frame dataset has the frame, the JPEG
starts and ends where its offsets say, timestamps increase, values are in range), copies them
into a new file under a temporary name, says in the attribute `recovered` what happened,
validates it (`multinet.validate`) and only then publishes it, never over an existing run.

The partial file is untrusted like any run file: it is only read, within its own datasets.
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import h5py
import numpy as np

from multinet.atomic import fsync_dir
from multinet.h5_safety import UnsafeFileError, outside_references
from multinet.run_layout import MAX_FRAME_PIXELS, MAX_SIDE, MIN_JPEG_BYTES, mode_names
from multinet.runs import CAMERAS, FORMAT_NAME, RUN_SUFFIX
from multinet.validate import validate

PER_FRAME = ("camera/timestamp", "control/steer", "control/motor", "mode/behavioral",
             "mode/operation")
MAX_COMPRESSION = 100  # LZF (raw frames) shrinks data at most ~90 times: 3 bytes for 264
COPY_BYTES = 64 << 20  # a cut dataset is copied this many bytes at a time
PARTIAL = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}\.partial$")


class RecoveryError(RuntimeError):
    """A partial file that cannot be made into a run; the message says why."""


@dataclass(frozen=True)
class Recovered:
    path: Path  # the published run
    frames: int  # whole frames kept
    declared: int  # frames the partial file's longest per-frame dataset had


def partial_owner(partial: Path) -> int | None:
    """The pid of the process that was writing this partial file (from its name), or None."""
    m = PARTIAL.match(partial.name)
    return int(m.group("pid")) if m else None


def process_alive(pid: int) -> bool:
    """True when a process with this id runs (or may: one of another user). A partial file whose
    writer lives is still being written, and is neither recovered nor cleaned up."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):  # gone, or no pid at all
        return False
    except PermissionError:  # another user's process
        return True
    return True


def final_name(partial: Path) -> Path:
    """Where a partial file's run is published: its intended name, or `-recovered[-k]` beside
    it when that name is taken."""
    m = PARTIAL.match(partial.name)
    if m is None or not m.group("name").endswith(RUN_SUFFIX):
        raise RecoveryError(f"{partial.name} is not a run writer's partial file")
    stem = m.group("name")[: -len(RUN_SUFFIX)]
    path, k = partial.with_name(stem + RUN_SUFFIX), 1
    while path.exists():
        path = partial.with_name(f"{stem}-recovered{'' if k == 1 else f'-{k}'}{RUN_SUFFIX}")
        k += 1
    return path


def recover_partial(partial: Path, *, note: Mapping[str, Any] | None = None) -> Recovered:
    """Publish the whole frames of `partial` as a valid run; the partial file is removed.

    `note` goes into the run's `recovered` attribute beside what was kept. Raises
    RecoveryError (the partial file left as it is) when nothing can be recovered.
    """
    partial = Path(partial)
    final = final_name(partial)
    tmp = partial.with_name(f".{final.name}.{os.getpid()}.recovering")
    if partial.is_symlink():
        raise RecoveryError(f"{partial.name} is a symbolic link, not a run writer's partial file")
    try:
        fd = os.open(partial, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        with open(fd, "rb") as raw, h5py.File(ClearedWriteFlag(raw), "r") as src:
            outside = outside_references(src)
            if outside:
                more = f" (and {len(outside) - 1} more)" if len(outside) > 1 else ""
                raise RecoveryError(f"{partial.name}: {outside[0]}{more}")
            n, declared = whole_frames(src, os.fstat(raw.fileno()).st_size)
            if n == 0:
                raise RecoveryError(f"{partial.name}: no whole frame was written")
            with h5py.File(tmp, "w", libver=("v110", "v110")) as dst:
                _copy_frames(src, dst, n)
                dst.attrs["recovered"] = json.dumps({
                    **(note or {}), "from": partial.name, "frames": n,
                    "frames_declared": declared,
                    "at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    except RecoveryError:
        tmp.unlink(missing_ok=True)
        raise
    except (OSError, KeyError, ValueError, TypeError, MemoryError) as e:
        tmp.unlink(missing_ok=True)
        raise RecoveryError(f"{partial.name} cannot be read: {e}") from None
    problems = validate(tmp)
    if problems:
        tmp.unlink(missing_ok=True)
        raise RecoveryError(f"{partial.name}: the recovered run is not valid: {problems[0]}")
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.link(tmp, final)  # never over an existing run
    tmp.unlink()
    partial.unlink()
    fsync_dir(final.parent)
    return Recovered(final, n, declared)


SIGNATURE = b"\x89HDF\r\n\x1a\n"


class ClearedWriteFlag(io.RawIOBase):
    """A partial file, read as if its writer had closed it.

    HDF5 (superblock version 2 and up, our `libver` v110) marks a file "open for write" in
    its superblock and refuses to open it again until that flag is cleared, which only a clean
    close (or the `h5clear` tool) does: a killed writer's file cannot be opened as it is. This
    view of the file shows the superblock with the flag cleared and its checksum recomputed;
    every other byte is the file's own, and the file itself is never written.
    """

    def __init__(self, raw: BinaryIO) -> None:
        self._raw = raw
        self._head = _cleared_superblock(raw.read(64))
        raw.seek(0)

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._raw.seek(offset, whence)

    def tell(self) -> int:
        return self._raw.tell()

    def readinto(self, buffer: Any) -> int:
        start = self._raw.tell()
        n = self._raw.readinto(buffer)
        if n and start < len(self._head):
            end = min(n, len(self._head) - start)
            memoryview(buffer)[:end] = self._head[start : start + end]
        return n or 0


def _cleared_superblock(head: bytes) -> bytes:
    """The first bytes of an HDF5 file with the superblock's status flags cleared (v2/v3
    superblock: signature, version, offset and length sizes, flags, four addresses, then a
    Jenkins lookup3 checksum of what precedes it); other files are returned unchanged."""
    if len(head) < 12 or not head.startswith(SIGNATURE) or head[8] < 2 or head[11] == 0:
        return head
    end = 12 + 4 * head[9]  # the four addresses are `size of offsets` bytes each
    if len(head) < end + 4:
        return head
    body = bytearray(head[:end])
    body[11] = 0
    return bytes(body) + struct.pack("<I", lookup3(bytes(body))) + head[end + 4 :]


_M = 0xFFFFFFFF  # lookup3 works on 32-bit words


def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & _M


def _mix(a: int, b: int, c: int) -> tuple[int, int, int]:
    for x, y, k in ((0, 2, 4), (1, 0, 6), (2, 1, 8), (0, 2, 16), (1, 0, 19), (2, 1, 4)):
        v = [a, b, c]
        v[x] = ((v[x] - v[y]) & _M) ^ _rot(v[y], k)  # a -= c; a ^= rot(c, 4); ...
        v[y] = (v[y] + v[(x + 1) % 3]) & _M  # c += b; ...
        a, b, c = v
    return a, b, c


def _final(a: int, b: int, c: int) -> int:
    for x, y, k in ((2, 1, 14), (0, 2, 11), (1, 0, 25), (2, 1, 16), (0, 2, 4), (1, 0, 14),
                    (2, 1, 24)):
        v = [a, b, c]
        v[x] = ((v[x] ^ v[y]) - _rot(v[y], k)) & _M  # c ^= b; c -= rot(b, 14); ...
        a, b, c = v
    return c


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 `hashlittle`, the checksum of HDF5's metadata (H5checksum.c)."""
    n = len(data)
    a = b = c = (0xDEADBEEF + n + initval) & _M
    i = 0
    while n - i > 12:
        x, y, z = struct.unpack_from("<3I", data, i)
        a, b, c = _mix((a + x) & _M, (b + y) & _M, (c + z) & _M)
        i += 12
    if n == i:
        return c
    x, y, z = struct.unpack("<3I", data[i:].ljust(12, b"\0"))  # the tail, zero-padded
    return _final((a + x) & _M, (b + y) & _M, (c + z) & _M)


def whole_frames(f: h5py.File, file_size: int) -> tuple[int, int]:
    """(frames whose every part is on disk and sane, frames the longest dataset declares).

    Lengths are declared, not proven: a frame written takes at least its 8-byte timestamp in
    the file, so no more than `file_size` / 8 frames (nor stream bytes beyond the file's size)
    are read, whatever a damaged or hostile file declares."""
    if f.attrs.get("format") != FORMAT_NAME:
        raise RecoveryError(f"not a run file (format {f.attrs.get('format')!r})")
    lengths = [len(f[k]) for k in PER_FRAME]
    encoding = f["camera"].attrs.get("encoding", "jpeg")
    for side in CAMERAS:
        key = f"camera/{side}"
        lengths.append(len(f[f"{key}_offsets"]) - 1 if encoding == "jpeg" else len(f[key]))
    n = max(0, min(*lengths, file_size // 8))
    if encoding != "jpeg":
        n = min(n, _raw_frames_within(f, file_size))
    declared = max(lengths)
    if encoding == "jpeg":
        for side in CAMERAS:
            n = min(n, _whole_jpegs(f[f"camera/{side}"], f[f"camera/{side}_offsets"][: n + 1],
                                    file_size))
    n = min(n, _sane_prefix(f, n))
    return n, declared


def _raw_frames_within(f: h5py.File, file_size: int) -> int:
    """How many raw frames may be read: the declared size within the run layout's limits, and
    no more frames than the file's bytes could hold, compressed at most MAX_COMPRESSION times
    (a partial file that declares 8192x8192 frames must not make the reader read gigabytes
    that are not there; `_copy_cut` reads them COPY_BYTES at a time)."""
    h, w = f["camera"].attrs.get("height"), f["camera"].attrs.get("width")
    if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (h, w)):
        raise RecoveryError(f"/camera: height and width must be integers, found {h!r}, {w!r}")
    h, w = int(h), int(w)
    if not (0 < h <= MAX_SIDE and 0 < w <= MAX_SIDE and h * w <= MAX_FRAME_PIXELS):
        raise RecoveryError(f"/camera: frames of {h}x{w} pixels; a run has 1..{MAX_SIDE} a "
                            f"side and at most {MAX_FRAME_PIXELS} pixels a frame")
    for side in CAMERAS:
        ds = f[f"camera/{side}"]
        if ds.dtype != np.uint8 or ds.shape[1:] != (h, w, 3):
            raise RecoveryError(f"/camera/{side}: expected uint8 (N, {h}, {w}, 3), found "
                                f"{ds.dtype} {ds.shape}")
    return file_size * MAX_COMPRESSION // (2 * h * w * 3)  # both cameras' frames are in it


def _whole_jpegs(stream: h5py.Dataset, offsets: np.ndarray, file_size: int) -> int:
    """Frames from the start whose bytes lie in the stream and run from SOI to EOI."""
    size = min(len(stream), file_size)
    ok = (np.diff(offsets) >= MIN_JPEG_BYTES) & (offsets[1:] <= size) & (offsets[:-1] >= 0)
    bad = np.flatnonzero(~ok)
    k = int(bad[0]) if len(bad) else len(offsets) - 1
    if k == 0:
        return 0
    data = stream[: int(offsets[k])]
    starts, ends = offsets[:k], offsets[1 : k + 1]
    good = (data[starts] == 0xFF) & (data[starts + 1] == 0xD8) & (data[ends - 1] == 0xD9) \
        & (data[ends - 2] == 0xFF)
    bad = np.flatnonzero(~good)
    return int(bad[0]) if len(bad) else k


def _sane_prefix(f: h5py.File, n: int) -> int:
    """Frames from the start whose timestamps increase and whose values are in range (a
    dataset resized but not yet written holds zeros)."""
    t = np.asarray(f["camera/timestamp"][:n], dtype=np.float64)
    steer = np.asarray(f["control/steer"][:n], dtype=np.float64)
    motor = np.asarray(f["control/motor"][:n], dtype=np.float64)
    ok = np.isfinite(t) & (steer >= 0) & (steer <= 1) & (motor >= 0) & (motor <= 1)
    ok[1:] &= np.diff(t) > 0
    for key in ("mode/behavioral", "mode/operation"):
        try:
            names = mode_names(f[key], key)
        except UnsafeFileError as e:
            raise RecoveryError(str(e)) from None
        ok &= np.asarray(f[key][:n]) < len(names)
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if len(bad) else n


def _copy_frames(src: h5py.File, dst: h5py.File, n: int) -> None:
    """Every group, dataset and attribute of `src`, the per-frame ones cut to `n` frames.

    The cut datasets are written anew at their length (shrinking a copy of one that declares
    10^12 entries took HDF5 5 s a dataset); the rest is copied as it is."""
    keep = _frame_lengths(src, n)  # dataset path -> entries kept
    for key, value in src.attrs.items():
        dst.attrs[key] = value
    for name, obj in src.items():
        if not isinstance(obj, h5py.Group) or not any(k.startswith(f"{name}/") for k in keep):
            src.copy(obj, dst, name=name)
            continue
        group = dst.create_group(name)
        for key, value in obj.attrs.items():
            group.attrs[key] = value
        for child, item in obj.items():
            path = f"{name}/{child}"
            if path in keep and isinstance(item, h5py.Dataset):
                _copy_cut(item, group, child, keep[path])
            else:
                obj.copy(item, group, name=child)
    dst.attrs["n_frames"] = n


def _frame_lengths(src: h5py.File, n: int) -> dict[str, int]:
    keep = dict.fromkeys(PER_FRAME, n)
    for side in CAMERAS:
        key = f"camera/{side}"
        if src["camera"].attrs.get("encoding", "jpeg") == "jpeg":
            keep[f"{key}_offsets"] = n + 1
            keep[key] = int(src[f"{key}_offsets"][n])
        else:
            keep[key] = n
    return keep


def _copy_cut(ds: h5py.Dataset, group: h5py.Group, name: str, length: int) -> None:
    """The first `length` entries of `ds`, read COPY_BYTES at a time (never all at once)."""
    out = group.create_dataset(name, shape=(length, *ds.shape[1:]), dtype=ds.dtype,
                               maxshape=ds.maxshape, chunks=ds.chunks, compression=ds.compression)
    row = max(1, int(np.prod(ds.shape[1:], dtype=np.int64)) * ds.dtype.itemsize)
    step = max(1, COPY_BYTES // row)
    for start in range(0, length, step):
        stop = min(length, start + step)
        out[start:stop] = ds[start:stop]
    for key, value in ds.attrs.items():
        out.attrs[key] = value


__all__ = ["Recovered", "RecoveryError", "final_name", "partial_owner", "recover_partial",
           "whole_frames"]
