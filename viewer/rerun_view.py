"""A run and its models' predictions in Rerun: logged column-wise, exported, or served.

What a recording holds is `viewer.rerun_recording` (the one writer, shared with the live drive);
this module logs a whole recorded run through it (`log_run`), writes it to an `.rrd` atomically
(`export_rrd`), and serves the shown run and live drives to the embedded web viewer
(`RerunService`).

`RerunService` opens no port of its own: the shown run is exported to an `.rrd` file in the
workspace's `.cache/rerun/`, and the API (`viewer.routers.rerun`, on its own port, behind its
Host and Origin checks) streams that file, and each live drive's growing recording, over HTTP to
the web viewer, whose files are served by the API too (`viewer.rerun_web`). See docs/VIEWS.md
and docs/SECURITY.md.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import numpy as np
import rerun as rr

from multinet.atomic import fsync_dir
from multinet.exporters.common import ExportError, ExportRequest, one_run
from multinet.labels import LabelFormatError, effective_behavioral, load_labels
from multinet.modes import OperationMode, to_segments
from multinet.moments import N_STEPS
from multinet.predict import split_prediction
from multinet.runs import CAMERAS, Run
from multinet.trajectory import future_controls, image_strips, predict_paths, run_geometry
from viewer import palette
from viewer.paths import STRIDE
from viewer.rerun_recording import (
    APP_ID,
    CORRECTION,
    FRAME,
    GROUND_TRUTH,
    TIME,
    RecordingWriter,
    clock_is_epoch,
    first_prediction_frames,
    make_blueprint,
    model_series_colors,
    release_closed_recordings,
)

API_PREFIX = "/api/v1"
# Frames per images chunk: about 3 MB of 94x168 JPEG, so the viewer shows the first frames while
# the rest arrive, and progress can be reported per block.
IMAGE_BLOCK = 512
# A shown run's file is kept this long after another replaced it: a page told of it a moment
# before may still be about to open it (it polls every 2 s), and a 404 there is an error.
RETIRE_S = 30.0

Predictions = Mapping[str, np.ndarray]
# model -> (frames (F,), 8-bit maps (F, 4, H, W) of the four images: `multinet.saliency`)
SaliencyLayers = Mapping[str, tuple[np.ndarray, np.ndarray]]
SALIENCY_IMAGES = {"left": 2, "right": 3}  # the images at t, the ones a recording shows
# model -> ((N, M, 20) predictions under each of its modes, the model's mode names)
Counterfactuals = Mapping[str, tuple[np.ndarray, Sequence[str]]]


class RerunViewError(RuntimeError):
    """The Rerun view could not start or show a run; the message says why."""


class PortInUseError(OSError):
    """An explicitly requested port is taken; the message names it and how to choose another."""


def pick_port(host: str, port: int, what: str) -> int:
    """`port` if free (0: a free one the OS picks); a taken explicit port raises PortInUseError.

    Rerun itself opens no port any more; viser's scene still checks its port with this.
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as e:
            raise PortInUseError(
                e.errno, f"{what} port {port} on {host} is not available ({e.strerror}); "
                f"choose another port or 0 for a free one"
            ) from None
        return int(s.getsockname()[1])


# ---------------------------------------------------------------------------------- logging


def _seconds(run: Run, frames: np.ndarray) -> np.ndarray:
    """The frames' capture times on the run's own clock (the `time` timeline), not the
    export's: a recording opened later shows when the run was driven."""
    return np.asarray(run.timestamps, dtype=np.float64)[frames]


def _log_images(w: RecordingWriter, run: Run,
                progress: Callable[[float], None] | None) -> None:
    """Both cameras' frames as JPEG, the stored bytes (re-encoded only for raw runs)."""
    n = len(run)
    for start in range(0, n, IMAGE_BLOCK):
        frames = np.arange(start, min(start + IMAGE_BLOCK, n))
        for side in CAMERAS:
            w.log_images(side, frames, _seconds(run, frames),
                         [run.jpeg(int(i), side) for i in frames])
        if progress is not None:
            progress(frames[-1] / max(n - 1, 1))


def _log_controls(w: RecordingWriter, run: Run) -> None:
    """The recorded steer and motor, the ground truth every prediction is compared with."""
    frames = np.arange(len(run))
    w.log_scalars("steer", GROUND_TRUTH, frames, _seconds(run, frames), run.steer)
    w.log_scalars("motor", GROUND_TRUTH, frames, _seconds(run, frames), run.motor)


def _log_prediction(w: RecordingWriter, run: Run, name: str, pred: np.ndarray,
                    stride: int) -> None:
    """A model's first predicted steer and motor, at the frame they belong to (the rule, k=0).

    The curve then lies over the ground truth it should match; a lag or a bias is plain to see.
    """
    moments = np.flatnonzero(np.isfinite(pred).all(axis=1))
    frames = first_prediction_frames(moments, stride)
    keep = frames < len(run)
    steer, motor = split_prediction(pred[moments[keep]])  # (F, 10) each
    w.log_scalars("steer", name, frames[keep], _seconds(run, frames[keep]), steer[:, 0])
    w.log_scalars("motor", name, frames[keep], _seconds(run, frames[keep]), motor[:, 0])


def _log_paths(w: RecordingWriter, run: Run, name: str, frames: np.ndarray,
               steer: np.ndarray, motor: np.ndarray, stride: int) -> None:
    """Paths on the ground from (F, 10) steer and motor, drawn into both camera images."""
    geo = run_geometry(run, stride)
    paths = predict_paths(steer, motor, car=geo.car, dt=geo.dt)  # (F, 11, 2) metres
    for side in CAMERAS:
        uv, ok = image_strips(paths, geo.camera, side)  # (F, 11, 2) pixels, (F, 11)
        w.log_paths(side, name, frames, _seconds(run, frames), uv, ok)


def _log_counterfactuals(w: RecordingWriter, run: Run, model: str, values: np.ndarray,
                         modes: Sequence[str], behavioral: np.ndarray, stride: int) -> None:
    """A model's path under every mode it knows at every frame, into both camera images; each
    mode's path is wide where it is the frame's recorded (effective) mode."""
    from multinet.counterfactual import mode_paths

    n = len(run)
    if np.asarray(values).shape != (n, len(modes), 2 * N_STEPS):
        raise ValueError(f"counterfactuals of {model!r} must be ({n}, {len(modes)}, "
                         f"{2 * N_STEPS}) for {run.path.name}, got {np.asarray(values).shape}")
    geo = run_geometry(run, stride)
    paths = mode_paths(values, geo)  # (N, M, 11, 2) metres
    recorded = np.asarray(run.behavioral_names)[np.asarray(behavioral)]  # (N,) mode names
    frames = np.arange(n)
    w.log_counterfactual_style(model, modes)
    for side in CAMERAS:
        for k, mode in enumerate(modes):
            uv, ok = image_strips(paths[:, k], geo.camera, side)  # (N, 11, 2), (N, 11)
            w.log_counterfactual_paths(side, model, mode, frames, _seconds(run, frames), uv, ok,
                                       recorded == mode)


def _log_modes(w: RecordingWriter, run: Run, behavioral: np.ndarray) -> None:
    """Behavioral and operation modes, and corrections, as lanes that change at segment starts.

    `behavioral` is what a person last labelled; where it differs from the recording, the
    recorded modes get their own lane (`modes/recorded`), so both travel in the file.
    """
    relabelled = bool((np.asarray(behavioral) != np.asarray(run.behavioral)).any())
    w.log_lanes(run.behavioral_names, run.operation_names, recorded=relabelled)
    if relabelled:
        segments = to_segments(np.asarray(run.behavioral))
        frames = np.array([s.start for s in segments], dtype=np.int64)
        w.log_states("recorded", frames, _seconds(run, frames),
                     [run.behavioral_names[s.value] for s in segments])
    for lane, values, names in (("behavioral", behavioral, run.behavioral_names),
                                ("operation", run.operation, run.operation_names)):
        segments = to_segments(values)
        frames = np.array([s.start for s in segments], dtype=np.int64)
        w.log_states(lane, frames, _seconds(run, frames), [names[s.value] for s in segments])
    corrected = np.asarray(run.operation) == OperationMode.CORRECTIONAL
    segments = to_segments(corrected.astype(np.uint8))
    frames = np.array([s.start for s in segments], dtype=np.int64)
    states = [CORRECTION if s.value else "" for s in segments]  # "" ends a lane segment
    w.log_states("correction", frames, _seconds(run, frames), states)


def _log_labels(rec: rr.RecordingStream, run: Run, behavioral: np.ndarray) -> None:
    """The label edits themselves (the sidecar's version and edits), as a recording property.

    The lanes show their effect; this keeps which frames a person set to which mode, so a
    recording opened later says how its labels came to be.
    """
    try:
        labels = load_labels(run)
    except LabelFormatError:  # a shown run's modes came in `behavioral`; they still draw
        return
    if not labels.version:
        return
    data = labels.to_json()
    rec.send_property("labels", rr.AnyValues(
        version=labels.version, edits=json.dumps(data["edits"]),
        folded=json.dumps(data.get("base", [])),
        relabelled_frames=int((np.asarray(behavioral) != np.asarray(run.behavioral)).sum())))


def _check_inputs(run: Run, predictions: Predictions | None,
                  behavioral: np.ndarray | None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    n = len(run)
    checked: dict[str, np.ndarray] = {}
    for name, pred in (predictions or {}).items():
        arr = np.asarray(pred, dtype=np.float64)
        if arr.shape != (n, 2 * N_STEPS):
            raise ValueError(
                f"predictions of {name!r} must be ({n}, {2 * N_STEPS}) for {run.path.name} "
                f"(NaN rows where there is no moment), got {arr.shape}"
            )
        checked[name] = arr
    b = effective_behavioral(run) if behavioral is None else np.asarray(behavioral)
    if b.shape != (n,):
        raise ValueError(f"behavioral modes must be ({n},) for {run.path.name}, got {b.shape}")
    return checked, b


def log_run(run_path: Path, rec: rr.RecordingStream, *, predictions: Predictions | None = None,
            behavioral: np.ndarray | None = None,
            progress: Callable[[float], None] | None = None, stride: int = STRIDE,
            colors: Mapping[str, str] | None = None,
            saliency: SaliencyLayers | None = None,
            counterfactuals: Counterfactuals | None = None) -> None:
    """Log a whole run, and (N, 20) predictions per model (NaN rows: no moment), to `rec`.

    `counterfactuals`: model -> ((N, M, 20) predictions under each of its M modes, the mode
    names), drawn as every mode's path (`camera/<side>/counterfactual/<model>/<mode>`).

    `behavioral` is the effective per-frame behavioral modes (labels applied); None reads the
    run's labels. `stride` is the frames between a moment's values (the models' training
    stride). `colors`: model -> palette colour (the workspace's `model_colors`); models not in
    it get `palette.model_colors` of the given names. Sends the blueprint too, so whatever sink
    `rec` has shows the intended layout. `progress` gets the fraction done, as the images (most
    of the work) are sent. `saliency`: model -> (frames, maps) logged as image layers over
    the frames at t (`_log_saliency`).
    """
    with Run(run_path) as run:
        preds, behavioral = _check_inputs(run, predictions, behavioral)
        w = RecordingWriter(rec, epoch=clock_is_epoch(run.timestamps))
        w.log_layout(Path(run_path).stem, run.width, run.height)
        rec.send_property("run", rr.AnyValues(run_id=run.run_id, file=Path(run_path).name,
                                              frames=len(run), models=",".join(preds)))
        _log_labels(rec, run, behavioral)
        _log_modes(w, run, behavioral)
        w.log_series_style(GROUND_TRUTH, palette.GROUND_TRUTH)
        _log_controls(w, run)
        all_frames = np.arange(len(run))
        steer, motor = future_controls(run.steer, run.motor, stride)  # (N, 10) each
        _log_paths(w, run, GROUND_TRUTH, all_frames, steer, motor, stride)
        for name, color in model_series_colors(list(preds), colors).items():
            pred = preds[name]
            w.log_series_style(name, color)
            _log_prediction(w, run, name, pred, stride)
            moments = np.flatnonzero(np.isfinite(pred).all(axis=1))
            p_steer, p_motor = split_prediction(pred[moments])  # (F, 10) each
            _log_paths(w, run, name, moments, p_steer, p_motor, stride)
        for name, (frames, heat) in (saliency or {}).items():
            _log_saliency(w, run, name, frames, heat)
        for name, (values, modes) in (counterfactuals or {}).items():
            _log_counterfactuals(w, run, name, values, modes, behavioral, stride)
        _log_images(w, run, progress)


def _log_saliency(w: RecordingWriter, run: Run, name: str, frames: np.ndarray,
                  heat: np.ndarray) -> None:
    """A model's saliency maps of the images at t, over the left and right frames."""
    frames = np.asarray(frames, dtype=np.int64)
    if heat.shape[:2] != (len(frames), 4) or (len(frames) and frames.max() >= len(run)):
        raise ValueError(f"saliency of {name!r}: maps {heat.shape} do not fit frames "
                         f"{len(frames)} of a run of {len(run)}")
    for side, image in SALIENCY_IMAGES.items():
        w.log_saliency(side, name, frames, _seconds(run, frames), heat[:, image])


# ----------------------------------------------------------------------------------- export


def export_rrd(run_path: Path, out_path: Path, *, predictions: Predictions | None = None,
               behavioral: np.ndarray | None = None,
               progress: Callable[[float], None] | None = None, overwrite: bool = False,
               stride: int = STRIDE, colors: Mapping[str, str] | None = None,
               saliency: SaliencyLayers | None = None,
               counterfactuals: Counterfactuals | None = None) -> Path:
    """Write a run (and predictions) to an .rrd file; returns its path.

    The file is written under a hidden temporary name in the same folder, flushed, closed (which
    writes the footer `rerun rrd verify` checks), fsynced and only then renamed to `out_path`;
    any failure or interrupt removes the temporary file, so `out_path` is either complete or
    absent (or, without `overwrite`, the file that was already there).
    """
    out = Path(out_path)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; choose another name or pass overwrite")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial")
    rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
    try:
        rec.set_sinks(rr.FileSink(tmp))
        log_run(run_path, rec, predictions=predictions, behavioral=behavioral, progress=progress,
                stride=stride, colors=colors, saliency=saliency,
                counterfactuals=counterfactuals)
        rec.flush()
        rec.disconnect()
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, out)
        else:
            os.link(tmp, out)  # fails if the name was taken meanwhile: never clobber
            os.unlink(tmp)
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        del rec  # the last reference: its threads end in the sweep
        release_closed_recordings()
    fsync_dir(out.parent)
    return out


def export(request: ExportRequest) -> Path:
    """`multinet-view export rrd`: one run (and its predictions) as an .rrd, atomically."""
    run_path = one_run(request, "an .rrd recording")
    if Path(request.out).suffix != ".rrd":
        raise ExportError(f"--out must be an .rrd file, not {request.out}")
    return export_rrd(run_path, Path(request.out), predictions=request.predictions,
                      progress=request.progress, overwrite=request.overwrite,
                      stride=request.stride, colors=request.colors, saliency=request.saliency)


# ---------------------------------------------------------------------------- the service


@dataclass
class LiveStream:
    """A live drive's recording: a file that grows while the drive runs, streamed as it grows."""

    token: str
    path: Path
    ended: threading.Event = field(default_factory=threading.Event)

    @property
    def url(self) -> str:
        return f"{API_PREFIX}/rerun/live/{self.token}.rrd"


def viewer_page(recording_url: str, *, follow: bool = False) -> str:
    """The page the Rerun pane opens (web/rerun/), pointed at a recording the API serves;
    `follow`: a live stream, whose newest frame the viewer keeps showing."""
    return f"/rerun/?url={quote(recording_url, safe='')}" + ("&follow=1" if follow else "")


def _remove_abandoned(root: Path) -> None:
    """Recording folders of servers that were killed (SIGKILL never reaches `stop`): a folder
    holds a full .rrd per run shown, so they would pile up. Folders of a live server stay."""
    from multinet.recovery import process_alive

    for folder in root.glob("served-*"):
        pid = folder.name.split("-")[1]
        if folder.is_dir() and not folder.is_symlink() and not (
                pid.isdigit() and process_alive(int(pid))):
            shutil.rmtree(folder, ignore_errors=True)


class RerunService:
    """What the embedded Rerun viewer shows, served by the API itself: no port of its own.

    `show_run` exports the run (and predictions) to `folder/<generation>.rrd` and bumps
    `generation`; `viewer_url` (the page's Rerun pane) and `recording_url` then point at it.
    A replaced file is kept for `retire_s` seconds (a page told of it just before may be about
    to open it), then unlinked at the next `show_run`, which on POSIX leaves a viewer still
    streaming it unharmed. No recording stream, thread or buffer stays alive between runs:
    the export closes its recording. `open_live` gives a live drive its growing recording file
    and URL; `close_live` ends its stream (readers see the end of the file) and removes it.
    """

    def __init__(self, folder: Path, *, retire_s: float = RETIRE_S) -> None:
        self.root = Path(folder)
        self.retire_s = retire_s
        self._retired: dict[int, float] = {}  # generation -> when another replaced it
        self.folder: Path | None = None
        self.generation = 0  # bumped by every show_run
        self.current_run: Path | None = None
        self._files: dict[int, Path] = {}
        self._live: dict[str, LiveStream] = {}
        self._lock = threading.Lock()

    @property
    def recording_url(self) -> str | None:
        if not self._files:
            return None
        return f"{API_PREFIX}/rerun/recordings/{self.generation}.rrd"

    @property
    def viewer_url(self) -> str:
        """The page the Rerun pane opens: our viewer page, on the shown run (if any)."""
        return viewer_page(self.recording_url) if self.recording_url else "/rerun/"

    def start(self) -> None:
        """Make sure the web viewer's files are at hand, and a private folder for recordings."""
        from viewer.rerun_web import ensure_viewer_files

        ensure_viewer_files()
        with self._lock:
            if self.folder is None:
                self.root.mkdir(parents=True, exist_ok=True)
                _remove_abandoned(self.root)
                self.folder = Path(tempfile.mkdtemp(prefix=f"served-{os.getpid()}-",
                                                    dir=self.root))

    def _need_folder(self) -> Path:
        if self.folder is None:
            raise RerunViewError("the Rerun view is not started; call start() first")
        return self.folder

    def show_run(self, run_path: Path, *, predictions: Predictions | None = None,
                 behavioral: np.ndarray | None = None, stride: int = STRIDE,
                 colors: Mapping[str, str] | None = None,
                 counterfactuals: Counterfactuals | None = None) -> None:
        """Replace what the viewer shows with this run (and predictions, counterfactuals)."""
        folder = self._need_folder()
        with self._lock:
            generation = self.generation + 1
        out = folder / f"{generation}.rrd"
        # exported first: the previous run stays on show meanwhile
        export_rrd(run_path, out, predictions=predictions, behavioral=behavioral,
                   stride=stride, colors=colors, overwrite=True, counterfactuals=counterfactuals)
        now = time.monotonic()
        with self._lock:
            if self._files:
                self._retired[self.generation] = now
            self._files[generation] = out
            old = [g for g, at in self._retired.items() if now - at >= self.retire_s]
            gone = [self._files.pop(g) for g in old]
            for g in old:
                del self._retired[g]
            self.generation, self.current_run = generation, Path(run_path)
        for path in gone:
            path.unlink(missing_ok=True)

    def recording_file(self, generation: int) -> Path | None:
        """The shown run's file, if `generation` is the one shown."""
        with self._lock:
            return self._files.get(generation)

    def open_live(self) -> LiveStream:
        folder = self._need_folder()
        token = uuid.uuid4().hex
        live = LiveStream(token, folder / f"live-{token}.rrd")
        with self._lock:
            self._live[token] = live
        return live

    def live_stream(self, token: str) -> LiveStream | None:
        with self._lock:
            return self._live.get(token)

    def close_live(self, live: LiveStream) -> None:
        """The drive ended: its stream ends; the file goes once readers have it open or not."""
        live.ended.set()
        with self._lock:
            self._live.pop(live.token, None)
        live.path.unlink(missing_ok=True)

    def stop(self) -> None:
        with self._lock:
            for live in self._live.values():
                live.ended.set()
            self._live.clear()
            self._files.clear()
            folder, self.folder = self.folder, None
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)

    def __enter__(self) -> RerunService:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


__all__ = [
    "APP_ID",
    "FRAME",
    "GROUND_TRUTH",
    "TIME",
    "LiveStream",
    "PortInUseError",
    "RerunService",
    "RerunViewError",
    "export",
    "export_rrd",
    "log_run",
    "make_blueprint",
    "pick_port",
    "viewer_page",
]
