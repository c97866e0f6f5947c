"""What every exporter shares: the request, the error, a run's content, the atomic publish.

A run is exported as a person last saw it: the behavioral modes are the effective labels
(`multinet.labels.effective_behavioral`), not the recorded ones, so label edits travel.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from multinet.atomic import fsync_dir
from multinet.labels import effective_behavioral
from multinet.runs import Run

# One convention for the controls in every export: DonkeyCar's and ROS's [-1, 1] (steer -1 full
# left, 1 full right; motor -1 full reverse, 0 stop, 1 full forward), not the run's [0, 1]. It is
# what the peers' own tools read (a tub's user/angle, a ROS Float32, LeRobot's donkeycar
# datasets), so an export works there without a conversion; each format also states it in its
# metadata (CONTROL_UNITS), and our importers read that back.
CONTROL_RANGE = (-1.0, 1.0)
CONTROL_UNITS = {
    "steer": "-1 full left, 0 straight, 1 full right (the run's steer s is 2 s - 1)",
    "motor": "-1 full reverse, 0 stop, 1 full forward (the run's motor m is 2 m - 1)",
}


def to_peer(values: np.ndarray | float) -> np.ndarray:
    """Run controls in [0, 1] -> the exports' [-1, 1] (CONTROL_RANGE), float64."""
    lo, hi = CONTROL_RANGE
    return lo + (hi - lo) * np.asarray(values, np.float64)


class ExportError(ValueError):
    """A run cannot be exported as asked; the message names the run or file and why."""


@dataclass(frozen=True)
class ExportRequest:
    """One export: which runs, where to, and what else to carry.

    `predictions` (model name -> (N, 20) values of runs[0], NaN rows where there is no moment)
    and `stride` are for formats that carry predictions; `colors` (model -> palette colour)
    and `saliency` (model -> frames and their uint8 heat maps, multinet.saliency) for views.
    `progress(fraction)` is called as the work goes.
    """

    runs: tuple[Path, ...]
    out: Path
    predictions: Mapping[str, np.ndarray] = field(default_factory=dict)
    stride: int = 1
    colors: Mapping[str, str] | None = None
    saliency: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None  # rrd only
    progress: Callable[[float], None] | None = None
    overwrite: bool = True
    codec: str | None = None  # lerobot: "av1" or "h264" (None: av1 where this PyAV has it)

    def tick(self, fraction: float) -> None:
        if self.progress is not None:
            self.progress(min(max(fraction, 0.0), 1.0))


@dataclass(frozen=True)
class RunContent:
    """A run's per-frame values as exported: capture times, controls, effective modes."""

    name: str
    run_id: str
    timestamps: np.ndarray  # (N,) float64 seconds, the run's own clock
    steer: np.ndarray  # (N,) in [0, 1]
    motor: np.ndarray
    behavioral: np.ndarray  # (N,) effective (labels applied)
    operation: np.ndarray
    behavioral_names: tuple[str, ...]
    operation_names: tuple[str, ...]
    stereo: bool
    height: int
    width: int

    @staticmethod
    def of(run: Run) -> RunContent:
        return RunContent(
            name=Path(run.path).stem, run_id=run.run_id,
            timestamps=np.asarray(run.timestamps, np.float64),
            steer=np.asarray(run.steer, np.float64), motor=np.asarray(run.motor, np.float64),
            behavioral=np.asarray(effective_behavioral(run)),
            operation=np.asarray(run.operation),
            behavioral_names=tuple(run.behavioral_names),
            operation_names=tuple(run.operation_names),
            stereo=bool(run.attrs.get("stereo", True)), height=run.height, width=run.width)

    def nanoseconds(self, where: str) -> np.ndarray:
        """Capture times as integer nanoseconds; formats that store unsigned times need t >= 0."""
        if self.timestamps.size and self.timestamps[0] < 0:
            raise ExportError(f"{where}: timestamps start at {self.timestamps[0]:.3f} s, before "
                              "the epoch; this format stores times from 0")
        return np.round(self.timestamps * 1e9).astype(np.int64)


def temporary_beside(out: Path) -> Path:
    """A hidden name in out's folder (same file system, so the rename is atomic)."""
    return out.with_name(f".{out.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial")


@contextlib.contextmanager
def atomic_output(out: Path, *, overwrite: bool, folder: bool = False) -> Iterator[Path]:
    """Yields a temporary path to write; on success it is fsynced and renamed to `out`.

    A file output may replace an existing file (overwrite=True: one rename); a folder output
    (a tub) never replaces anything, since a rename cannot swap a folder atomically. On any
    failure the temporary file or folder is removed and `out` is as it was.
    """
    if out.exists() and (folder or not overwrite or not out.is_file()):
        what = "folder" if out.is_dir() else "file"
        raise ExportError(f"{out} exists ({what}); choose a new name"
                          + ("" if folder else " or a file to replace"))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_beside(out)
    try:
        yield tmp
        if folder:
            # one flush of everything written, not an fsync per file: a tub is thousands of
            # images, and 3,000 fsyncs took 20 s here against well under one for a sync
            os.sync()
            os.rename(tmp, out)  # fails if out appeared meanwhile: never clobber a folder
        else:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, out)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        raise
    fsync_dir(out.parent)


def one_run(request: ExportRequest, fmt: str) -> Path:
    """The single run of a one-run format, or an ExportError naming the format."""
    if len(request.runs) != 1:
        raise ExportError(f"{fmt} holds one run; give one RUN, not {len(request.runs)}")
    return request.runs[0]


__all__ = ["CONTROL_RANGE", "CONTROL_UNITS", "ExportError", "ExportRequest", "RunContent",
           "atomic_output", "one_run", "temporary_beside", "to_peer"]
