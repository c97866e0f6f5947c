"""The run file, format v1: one HDF5 file per recorded or simulated run (see docs/FORMAT.md).

A run file is written once, by `RunWriter`, under a temporary name that becomes the final name
only when the writer closes cleanly; it is never edited after that (labels live beside it).
`Run` reads it lazily: signals come whole as arrays, frames one at a time, so a long run costs
memory only for what is looked at. `validate` lists every problem a run file has, in words.
"""

from __future__ import annotations

import hashlib
import json
import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np
import simplejpeg

from multinet.atomic import fsync_dir
from multinet.h5_safety import UnsafeFileError
from multinet.modes import (
    BEHAVIORAL_NAMES,
    OPERATION_NAMES,
    OperationMode,
    Segment,
    autonomy_percent,
    correction_segments,
    frame_durations,
)
from multinet.run_layout import (
    CAMERAS,
    FORMAT_NAME,
    FORMAT_VERSION,
    attr,
    check_layout,
    decoded_attr,
    max_jpeg_bytes,
    offset_problems,
    value_problems,
)
from multinet.safe_open import check_regular

RUN_SUFFIX = ".h5"
SIGNAL_PROPERTIES = {"camera/timestamp": "timestamps", "control/steer": "steer",
                     "control/motor": "motor", "mode/behavioral": "behavioral",
                     "mode/operation": "operation"}  # dataset -> the Run property that reads it
DIGEST_FRAMES = 32  # frames per camera read into a run's content digest
MAX_EXTRA_BYTES = 256 << 20  # an extra dataset (world geometry, GPS) loaded whole
Encoding = Literal["jpeg", "raw"]
Camera = Literal["left", "right"]
# The shortest run: a frame rate, a period and every sync tolerance need two frames. One rule,
# shared by import (a shorter episode is skipped), curate (a shorter cut is refused) and export.
MIN_RUN_FRAMES = 2


def too_short(frames: int) -> str | None:
    """Why a run of `frames` frames cannot be a run, or None when it can."""
    if frames >= MIN_RUN_FRAMES:
        return None
    return f"{frames} frame(s); a run needs at least {MIN_RUN_FRAMES}"

# Units and meaning of every dataset, written as its `units` attribute so the file explains itself.
UNITS = {
    "camera/timestamp": "seconds (float64), strictly increasing",
    "control/steer": "unit interval: 0 full left, 0.5 straight, 1 full right",
    "control/motor": "unit interval: 0 full reverse, 0.5 stop, 1 about 9 m/s forward",
    "mode/behavioral": "index into the attribute `names`",
    "mode/operation": "index into the attribute `names`",
}


class RunFormatError(ValueError):
    """A file is not a readable multinet run; the message says what was found and what to do."""


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def encode_jpeg(image: np.ndarray, quality: int = 90) -> bytes:
    """An HxWx3 uint8 image as JPEG bytes (4:4:4, since thin path edges suffer at 4:2:0).

    simplejpeg (libjpeg-turbo) rather than Pillow: at 94x168 a call is dominated by overhead, and
    simplejpeg measured 150 us per decode against Pillow's 280 us on this project's 2-core machine.
    """
    return simplejpeg.encode_jpeg(
        np.ascontiguousarray(image), quality=quality, colorsubsampling="444"
    )


def decode_jpeg(data: bytes | np.ndarray) -> np.ndarray:
    """JPEG bytes as an HxWx3 uint8 array."""
    return simplejpeg.decode_jpeg(data if isinstance(data, bytes) else data.tobytes())


def _attr_value(value: Any) -> Any:
    """HDF5 attributes hold scalars, strings and arrays; dicts and lists go in as JSON text."""
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value)
    return value


class RunWriter:
    """Streams frames and signals into a new run file; the file appears only on a clean close.

    Frames are buffered in small blocks (`block` frames) and appended to resizable datasets, so a
    run of any length is written in constant memory. Use as a context manager: leaving the block
    with an exception deletes the partial file, leaving it normally publishes the run.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        height: int = 94,
        width: int = 168,
        encoding: Encoding = "jpeg",
        jpeg_quality: int = 90,
        frame_rate: float = 30.0,
        source: str = "",
        attrs: Mapping[str, Any] | None = None,
        behavioral_names: tuple[str, ...] = BEHAVIORAL_NAMES,
        operation_names: tuple[str, ...] = OPERATION_NAMES,
        overwrite: bool = False,
        block: int = 128,
        run_id: str | None = None,
        created: str | None = None,
    ) -> None:
        if encoding not in ("jpeg", "raw"):
            raise ValueError(f"encoding must be 'jpeg' or 'raw', not {encoding!r}")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, not {jpeg_quality}")
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(
                f"{self.path} exists; runs are never overwritten, pick a new name"
            )
        self.height, self.width, self.encoding = height, width, encoding
        self.jpeg_quality = jpeg_quality
        self._n_modes = (len(behavioral_names), len(operation_names))
        self._overwrite = overwrite
        self._block = block
        self._pending: dict[str, list[Any]] = {k: [] for k in self._keys()}
        self.n = 0
        self._last_t = -np.inf
        self._tmp = self.path.with_name(
            f".{self.path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial"
        )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # libver v110, not "latest": HDF5 2.x formats are unreadable by h5dump 1.10 (Debian)
        self._f = h5py.File(self._tmp, "w", libver=("v110", "v110"), track_order=False)
        # run_id and created may be given so that a seeded simulator writes identical bytes
        self._identity = (run_id or uuid.uuid4().hex, created or _now())
        try:
            self._create_layout(frame_rate, source, attrs or {}, behavioral_names, operation_names)
        except BaseException:  # e.g. an attribute HDF5 cannot hold: leave no partial file behind
            self.abort()
            raise

    @staticmethod
    def _keys() -> tuple[str, ...]:
        return (
            "camera/left",
            "camera/right",
            "camera/timestamp",
            "control/steer",
            "control/motor",
            "mode/behavioral",
            "mode/operation",
        )

    def _create_layout(
        self,
        frame_rate: float,
        source: str,
        attrs: Mapping[str, Any],
        behavioral_names: tuple[str, ...],
        operation_names: tuple[str, ...],
    ) -> None:
        f = self._f
        f.attrs.update(
            {
                "format": FORMAT_NAME,
                "format_version": FORMAT_VERSION,
                "run_id": self._identity[0],
                "created": self._identity[1],
                "frame_rate": float(frame_rate),
                "source": source,
            }
        )
        for key, value in attrs.items():
            f.attrs[key] = _attr_value(value)
        cam = f.create_group("camera")
        cam.attrs.update({"encoding": self.encoding, "height": self.height, "width": self.width})
        for name in CAMERAS:
            if self.encoding == "raw":
                ds = cam.create_dataset(
                    name,
                    shape=(0, self.height, self.width, 3),
                    dtype=np.uint8,
                    maxshape=(None, self.height, self.width, 3),
                    chunks=(1, self.height, self.width, 3),
                    compression="lzf",
                )
            else:
                # one byte stream per camera, frame i at offsets[i]:offsets[i+1]; measured 15 us
                # a frame read against 230 us for a variable-length dataset
                ds = cam.create_dataset(
                    name, shape=(0,), dtype=np.uint8, maxshape=(None,), chunks=(1 << 16,)
                )
                off = cam.create_dataset(
                    f"{name}_offsets", shape=(1,), dtype=np.int64, maxshape=(None,), chunks=(4096,)
                )
                off.attrs["units"] = (
                    "byte offsets into the stream: frame i is [offsets[i], offsets[i+1])"
                )
            ds.attrs["units"] = f"RGB uint8 {self.height}x{self.width}, " + (
                "raw" if self.encoding == "raw" else "JPEG byte stream, frames split by *_offsets"
            )
        for key, dtype in (
            ("camera/timestamp", np.float64),
            ("control/steer", np.float32),
            ("control/motor", np.float32),
            ("mode/behavioral", np.uint8),
            ("mode/operation", np.uint8),
        ):
            ds = f.create_dataset(key, shape=(0,), dtype=dtype, maxshape=(None,), chunks=(4096,))
            ds.attrs["units"] = UNITS[key]
        f["mode/behavioral"].attrs["names"] = json.dumps(list(behavioral_names))
        f["mode/operation"].attrs["names"] = json.dumps(list(operation_names))

    def append(
        self,
        left: np.ndarray | bytes,
        right: np.ndarray | bytes,
        *,
        timestamp: float,
        steer: float,
        motor: float,
        behavioral: int,
        operation: int = OperationMode.EXPERT,
    ) -> None:
        """Add one frame: the stereo pair and the signals at its timestamp.

        Frames are HxWx3 uint8 arrays, or, for a jpeg run, JPEG files (bytes) stored as they
        are: copying frames from run to run (`multinet.curate`) must not decode and encode
        again, which would lose quality with every copy. A JPEG's header must declare H x W.
        """
        for name, img in (("left", left), ("right", right)):
            if isinstance(img, bytes):
                if self.encoding != "jpeg":
                    raise ValueError(f"{name} frame is JPEG bytes; a raw run takes arrays")
                h, w, *_ = simplejpeg.decode_jpeg_header(img)
                if (h, w) != (self.height, self.width):
                    raise ValueError(f"{name} JPEG is {h}x{w}, the run is "
                                     f"{self.height}x{self.width}")
            elif img.shape != (self.height, self.width, 3) or img.dtype != np.uint8:
                raise ValueError(
                    f"{name} frame must be uint8 {(self.height, self.width, 3)}, "
                    f"got {img.dtype} {img.shape}"
                )
        if not timestamp > self._last_t:
            raise ValueError(f"timestamps must increase: {timestamp} after {self._last_t}")
        for name, v in (("steer", steer), ("motor", motor)):
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        if not 0 <= behavioral < self._n_modes[0] or not 0 <= operation < self._n_modes[1]:
            raise ValueError(f"mode out of range: behavioral {behavioral}, operation {operation}")
        self._last_t = timestamp
        p = self._pending
        if self.encoding == "jpeg":
            for key, img in (("camera/left", left), ("camera/right", right)):
                as_jpeg = img if isinstance(img, bytes) else encode_jpeg(img, self.jpeg_quality)
                p[key].append(as_jpeg)
        else:
            p["camera/left"].append(left)
            p["camera/right"].append(right)
        for key, v in (
            ("camera/timestamp", timestamp),
            ("control/steer", steer),
            ("control/motor", motor),
            ("mode/behavioral", behavioral),
            ("mode/operation", operation),
        ):
            p[key].append(v)
        if len(p["camera/timestamp"]) >= self._block:
            self._flush()

    def _flush(self) -> None:
        k = len(self._pending["camera/timestamp"])
        if k == 0:
            return
        for key, values in self._pending.items():
            if self.encoding == "jpeg" and key in ("camera/left", "camera/right"):
                self._append_jpeg(key, values)
            else:
                ds = self._f[key]
                ds.resize(self.n + k, axis=0)
                ds[self.n : self.n + k] = np.asarray(values, dtype=ds.dtype)
            values.clear()
        self.n += k

    def _append_jpeg(self, key: str, frames: list[bytes]) -> None:
        stream, offsets = self._f[key], self._f[f"{key}_offsets"]
        end = int(offsets[-1])
        sizes = np.fromiter((len(b) for b in frames), dtype=np.int64, count=len(frames))
        stream.resize(end + int(sizes.sum()), axis=0)
        stream[end:] = np.frombuffer(b"".join(frames), dtype=np.uint8)
        offsets.resize(offsets.shape[0] + len(frames), axis=0)
        offsets[-len(frames) :] = end + np.cumsum(sizes)

    def add_dataset(
        self, name: str, data: np.ndarray, attrs: Mapping[str, Any] | None = None
    ) -> None:
        """Store extra data with the run (world geometry, GPS, IMU), e.g. name='world/path'."""
        ds = self._f.create_dataset(name, data=np.asarray(data))
        for key, value in (attrs or {}).items():
            ds.attrs[key] = _attr_value(value)

    def set_attrs(self, **attrs: Any) -> None:
        """Add or change root attributes (car and camera parameters, source) before closing."""
        for key, value in attrs.items():
            self._f.attrs[key] = _attr_value(value)

    def flush(self) -> None:
        """Write the frames so far and HDF5's own bookkeeping into the partial file.

        A process killed after a flush leaves a partial file whose frames up to here can be
        read back (`multinet.recovery`); live drives call this about once a second.
        """
        self._flush()
        self._f.flush()

    def close(self) -> Path:
        """Flush, fsync and publish the run under its final name; returns that path."""
        self._flush()
        if self.n == 0:
            self.abort()
            raise ValueError(f"{self.path}: a run needs at least one frame")
        self._f.attrs["n_frames"] = self.n
        self._f.flush()
        self._f.close()
        with open(self._tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        if self._overwrite:
            os.replace(self._tmp, self.path)
        else:
            os.link(self._tmp, self.path)  # fails if the name was taken meanwhile: never clobber
            os.unlink(self._tmp)
        fsync_dir(self.path.parent)
        return self.path

    def abort(self) -> None:
        """Drop the partial file; nothing appears under the final name."""
        if self._f.id.valid:
            self._f.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


@dataclass(frozen=True)
class RunSummary:
    """What `multinet-view info` prints and the runs list shows."""

    frames: int
    duration_s: float
    mode_seconds: dict[str, float]
    corrections: list[Segment] = field(default_factory=list)
    autonomy: float | None = None

    @staticmethod
    def of(
        timestamps: np.ndarray,
        behavioral: np.ndarray,
        operation: np.ndarray,
        names: tuple[str, ...] = BEHAVIORAL_NAMES,
    ) -> RunSummary:
        dur = frame_durations(timestamps)
        return RunSummary(
            frames=int(len(timestamps)),
            duration_s=float(dur.sum()),
            mode_seconds={n: float(dur[behavioral == i].sum()) for i, n in enumerate(names)},
            corrections=correction_segments(operation),
            autonomy=autonomy_percent(operation, timestamps),
        )


class Run:
    """A run file opened for reading. Signals load whole on first use; frames load one by one.

    The HDF5 handle is opened lazily and again after a fork, so a `Run` can be handed to
    DataLoader worker processes.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._f: h5py.File | None = None
        self._pid = -1
        try:
            self._open_layout(self._file())
        except (KeyError, TypeError, ValueError, OSError, RecursionError, MemoryError) as e:
            # the last two are a hostile file's doing: the file is refused, the reader lives on
            self.close()
            if isinstance(e, RunFormatError):
                raise
            raise RunFormatError(
                f"{self.path}: not a valid run ({e}); `multinet-view validate` lists its problems"
            ) from None

    def _open_layout(self, f: h5py.File) -> None:
        """Check the whole layout from metadata (`multinet.run_layout`) before reading anything.

        A file whose storage or links leave it, whose attributes are too large or too deep, or
        whose datasets disagree in length is refused here, so no endpoint ever reads it.
        """
        try:
            fmt, version = attr(f, "format"), attr(f, "format_version", -1)
        except UnsafeFileError as e:
            raise RunFormatError(f"{self.path}: root {e}") from None
        if fmt != FORMAT_NAME:
            raise RunFormatError(
                f"{self.path}: not a multinet run (no format={FORMAT_NAME!r} attribute)"
            )
        if version != FORMAT_VERSION or isinstance(version, bool):  # True == 1 in Python
            raise RunFormatError(
                f"{self.path}: format version {version}, this multinet-view reads {FORMAT_VERSION}"
            )
        layout = check_layout(f)
        if layout.problems:
            more = f" (and {len(layout.problems) - 1} more)" if len(layout.problems) > 1 else ""
            raise RunFormatError(
                f"{self.path}: not a valid run: {layout.problems[0]}{more}; "
                "`multinet-view validate` lists its problems"
            )
        self.encoding: Encoding = layout.encoding  # type: ignore[assignment]
        self.height, self.width = layout.height, layout.width
        self.attrs: dict[str, Any] = layout.attrs
        self.behavioral_names: tuple[str, ...] = layout.names["mode/behavioral"]
        self.operation_names: tuple[str, ...] = layout.names["mode/operation"]
        self._offsets: dict[str, np.ndarray] = {}
        self._n = layout.n_frames

    def value_problems(self) -> list[str]:
        """What `validate` finds wrong with the signals' values (NaN, order, range, mode
        indices): the one check both share (multinet.run_layout.value_problems). The reader
        itself stays lenient (health reports what it can of such a run); the runs list calls a
        run with any of them unreadable, as `validate` does."""
        names = {"mode/behavioral": self.behavioral_names,
                 "mode/operation": self.operation_names}
        problems: list[str] = []
        for key, prop in SIGNAL_PROPERTIES.items():
            problems += value_problems(key, getattr(self, prop), names)
        return problems

    def _file(self) -> h5py.File:
        if self._f is None or self._pid != os.getpid():
            try:
                check_regular(self.path, "run file")  # h5py opens by path: a FIFO would block
                self._f = h5py.File(self.path, "r")
            except OSError as e:
                raise RunFormatError(f"{self.path}: not a readable HDF5 file ({e})") from None
            self._pid = os.getpid()
            self._datasets: dict[str, h5py.Dataset] = {}
        return self._f

    def _ds(self, key: str) -> h5py.Dataset:
        """Dataset handles are cached: an h5py path lookup costs more than a small frame read."""
        f = self._file()
        ds = self._datasets.get(key)
        if ds is None:
            ds = self._datasets[key] = f[key]
        return ds

    def close(self) -> None:
        if self._f is not None and self._pid == os.getpid():
            self._f.close()
        self._f = None

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        return self._n

    @property
    def run_id(self) -> str:
        return str(self.attrs["run_id"])

    @property
    def frame_rate(self) -> float:
        return float(self.attrs["frame_rate"])

    @cached_property
    def content_digest(self) -> str:
        """A digest of what this run holds, for the keys of caches computed from it.

        A cache copied with a workspace (`.cache/`) is used only for the bytes it was computed
        from: the run id, names, sizes and times can all be the same for other bytes. Hashed:
        the root attributes, every signal and mode, the cameras' offsets (so any frame whose
        length differs) and DIGEST_FRAMES frames per camera spread over the run, read whole;
        on a 5,400-frame sample run this costs a few milliseconds, once per open run.
        """
        h = hashlib.sha256(b"multinet-run-digest/1/")
        h.update(json.dumps(self.attrs, sort_keys=True, default=str).encode())
        for key in ("camera/timestamp", "control/steer", "control/motor", "mode/behavioral",
                    "mode/operation"):
            h.update(np.ascontiguousarray(self._signal(key)).tobytes())
        sample = np.unique(np.linspace(0, max(self._n - 1, 0), DIGEST_FRAMES).astype(int))
        for camera in CAMERAS:
            if self.encoding == "jpeg":
                off = self._load_offsets(camera)
                h.update(np.ascontiguousarray(off).tobytes())
                stream = self._ds(f"camera/{camera}")
                for i in sample if self._n else ():
                    h.update(stream[off[i]: off[i + 1]].tobytes())
            else:
                frames = self._ds(f"camera/{camera}")
                for i in sample if self._n else ():
                    h.update(np.ascontiguousarray(frames[i]).tobytes())
        return h.hexdigest()[:24]

    def _signal(self, key: str) -> np.ndarray:
        arr = self._file()[key][...]
        arr.setflags(write=False)
        return arr

    @cached_property
    def timestamps(self) -> np.ndarray:
        return self._signal("camera/timestamp")

    @cached_property
    def steer(self) -> np.ndarray:
        return self._signal("control/steer")

    @cached_property
    def motor(self) -> np.ndarray:
        return self._signal("control/motor")

    @cached_property
    def behavioral(self) -> np.ndarray:
        """The behavioral modes as recorded; `multinet.labels` applies edits on top."""
        return self._signal("mode/behavioral")

    @cached_property
    def operation(self) -> np.ndarray:
        return self._signal("mode/operation")

    def frame(self, index: int, camera: Camera = "left") -> np.ndarray:
        """One HxWx3 uint8 frame; negative indices count from the end, as in Python."""
        if self.encoding == "jpeg":
            return decode_jpeg(self.jpeg(index, camera))
        return self._ds(f"camera/{camera}")[self._check(index)]

    def jpeg(self, index: int, camera: Camera = "left", quality: int = 90) -> bytes:
        """One frame as JPEG bytes, without re-encoding when the run stores JPEG.

        The stored frame's header is read (about a microsecond) and a frame that is not the
        run's declared size is refused: a few KB of JPEG can declare a 300 MB image, and
        whoever decodes it (this reader, the browser) would pay for it.
        """
        if self.encoding != "jpeg":
            return encode_jpeg(self.frame(index, camera), quality)
        i = self._check(index)
        off = self._offsets.get(camera)
        if off is None:
            off = self._offsets[camera] = self._load_offsets(camera)
        data = self._ds(f"camera/{camera}")[off[i] : off[i + 1]].tobytes()
        try:
            h, w, *_ = simplejpeg.decode_jpeg_header(data)
        except ValueError as e:
            raise RunFormatError(f"{self.path}: frame {i} ({camera}): {e}") from None
        if (h, w) != (self.height, self.width):
            raise RunFormatError(
                f"{self.path}: frame {i} ({camera}) is a {h}x{w} JPEG, the run declares "
                f"{self.height}x{self.width}"
            )
        return data

    def _load_offsets(self, camera: Camera) -> np.ndarray:
        """A camera's offsets, checked once: a frame must lie inside the stream and be no larger
        than its declared size allows, so a frame read is bounded."""
        key = f"camera/{camera}"
        off = self._ds(f"{key}_offsets")[...]
        problems = offset_problems(
            key, off, self._ds(key).shape[0], max_jpeg_bytes(self.height, self.width)
        )
        if problems:
            raise RunFormatError(f"{self.path}: {problems[0]}")
        return off

    def _check(self, index: int) -> int:
        n = self._n
        if not -n <= index < n:
            raise IndexError(f"frame {index} out of range for a run of {n} frames")
        return index % n

    def dataset(self, name: str, *, shape: tuple[int, ...] | None = None) -> np.ndarray | None:
        """An extra dataset stored with the run (e.g. 'world/path'), or None when absent.

        With `shape`, a dataset of another shape is None too, and is not read (an optional
        signal of the wrong shape is no signal: `multinet.run_signals`).
        Refused (RunFormatError) when it holds more than MAX_EXTRA_BYTES: sizes are declared by
        the file, and a declared size is not a promise.
        """
        f = self._file()
        ds = f.get(name)
        if not isinstance(ds, h5py.Dataset) or (shape is not None and ds.shape != shape):
            return None
        if ds.size * ds.dtype.itemsize > MAX_EXTRA_BYTES:
            raise RunFormatError(
                f"{self.path}: dataset /{name} declares {ds.shape} {ds.dtype}, more than the "
                f"{MAX_EXTRA_BYTES} bytes a reader loads"
            )
        return ds[...]

    def extra_datasets(self) -> list[str]:
        """Names of the datasets stored beyond the format's own (`world/path`, `sim/pose`).

        The file's layout was checked when it was opened: no links leave it.
        """
        names: list[str] = []
        own = {*RunWriter._keys(), *(f"camera/{c}_offsets" for c in CAMERAS)}
        self._file().visititems(
            lambda name, obj: names.append(name)
            if isinstance(obj, h5py.Dataset) and name not in own else None
        )
        return sorted(names)

    def dataset_attrs(self, name: str) -> dict[str, Any]:
        f = self._file()
        obj = f.get(name)
        if obj is None:
            return {}
        try:
            return {k: decoded_attr(obj.attrs, k, f"attribute {k!r}") for k in obj.attrs}
        except UnsafeFileError as e:
            raise RunFormatError(f"{self.path}: /{name}: {e}") from None

    def summary(self, behavioral: np.ndarray | None = None) -> RunSummary:
        """Frames, duration, time per behavioral mode, corrections, autonomy.

        Pass the effective behavioral modes (after label edits) to summarise those instead.
        """
        b = self.behavioral if behavioral is None else behavioral
        return RunSummary.of(self.timestamps, b, self.operation, self.behavioral_names)


def list_runs(folder: str | os.PathLike[str]) -> list[Path]:
    """Run files in a folder and below it, sorted; partial files (hidden names) are skipped."""
    root = Path(folder)
    return sorted(p for p in root.rglob(f"*{RUN_SUFFIX}") if not p.name.startswith("."))


def readable_runs(
    paths: Sequence[str | os.PathLike[str]],
) -> tuple[list[Path], list[tuple[Path, str]]]:
    """The run files the reader opens, and the others with the reason each is refused.

    Workspace-wide work (train with no --runs, evaluate, experiment, the int8 gate) skips a bad
    run with its reason instead of stopping on it: one stranger's file must not block the rest.
    The check is the reader's own (`Run`: the layout from metadata), so it costs no frames.
    """
    good: list[Path] = []
    bad: list[tuple[Path, str]] = []
    for path in map(Path, paths):
        try:
            Run(path).close()
        except RunFormatError as e:
            reason = str(e)
            bad.append((path, reason.removeprefix(f"{path}: ")))
        else:
            good.append(path)
    return good, bad


__all__ = [
    "CAMERAS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Run",
    "RunFormatError",
    "RunSummary",
    "RunWriter",
    "decode_jpeg",
    "encode_jpeg",
    "list_runs",
    "readable_runs",
]
