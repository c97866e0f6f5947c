"""A run and its models' predictions in Rerun: logged column-wise, exported, or served live.

What a recording holds, on the timelines `frame` (frame index) and `time` (seconds since the
run's first frame):
- `camera/left`, `camera/right`: the stereo frames as JPEG (`EncodedImage`, the stored bytes);
- `camera/<side>/path/<series>`: the ground-truth and each model's predicted path, projected
  into the image (`LineStrips2D`);
- `steer/<series>`, `motor/<series>`: ground truth and each model's first predicted value
  (`Scalars`), so the plots compare prediction and truth frame by frame;
- `modes/behavioral`, `modes/operation`, `modes/correction`: state lanes (`StateChange`), the
  paper's modes and the correction segments that feed DAgger.
`<series>` is `ground_truth` or a model name. Each stream is one `_log_<stream>` function that
sends its series in one `send_columns` call (images in blocks, see IMAGE_BLOCK); the blueprint is
declared in `make_blueprint`.

`RerunService` serves the live view on 127.0.0.1 only: the gRPC server is an in-process
`rr.GrpcServerSink(bind_ip=host)`, and the web viewer's files (shipped inside the rerun-sdk wheel)
are served by the wheel's own `rerun` binary with `--serve-web --bind host`, since
`rr.serve_web_viewer` in 0.41 binds every interface and takes no address. See docs/VIEWS.md.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from urllib.parse import quote

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from multinet.atomic import fsync_dir
from multinet.labels import effective_behavioral
from multinet.modes import OperationMode, to_segments
from multinet.moments import N_STEPS
from multinet.predict import split_prediction
from multinet.runs import CAMERAS, Run
from multinet.trajectory import future_controls, image_strips, predict_paths, run_geometry
from viewer.paths import GT_COLOR, STRIDE, series_color

APP_ID = "multinet-view"
FRAME = "frame"  # timeline: frame index, what the web page's timeline shows
TIME = "time"  # timeline: seconds since the run's first frame
GROUND_TRUTH = "ground_truth"
# Frames per images chunk: about 3 MB of 94x168 JPEG, so gRPC messages stay small, the viewer
# shows the first frames while the rest arrive, and progress can be reported per block.
IMAGE_BLOCK = 512
BEHAVIORAL_COLORS = {"direct": 0x4C9BE8FF, "follow": 0x57B35AFF, "furtive": 0xE8A33DFF}
OPERATION_COLORS = {"expert": 0x9E9E9EFF, "autonomous": 0x42A5F5FF, "correctional": 0xEF5350FF}
CORRECTION = "correction"
PATH_RADIUS = rr.Radius.ui_points(1.5)
BLOB_TYPE = pa.list_(pa.field("item", pa.uint8(), nullable=False))  # rerun.components.Blob
VEC2_TYPE = pa.list_(pa.field("item", pa.float32(), nullable=False), 2)
STRIP_TYPE = pa.list_(pa.field("item", VEC2_TYPE, nullable=False))  # components.LineStrip2D

Predictions = Mapping[str, np.ndarray]


class RerunViewError(RuntimeError):
    """The live Rerun view could not start or show a run; the message says why."""


class PortInUseError(OSError):
    """An explicitly requested port is taken; the message names it and how to choose another."""


# ---------------------------------------------------------------------------------- logging


def entity_part(name: str) -> str:
    """A model name as one entity path part (names may hold characters Rerun reserves)."""
    return rr.escape_entity_path_part(name)


def make_blueprint(width: int = 168, height: int = 94) -> rrb.Blueprint:
    """Stereo frames with paths on the left; steer, motor and the mode lanes on the right.

    The camera views are bounded to the image: a path starts under the car, below the frame's
    bottom edge, and without bounds the view would zoom out to show all of it.
    """
    bounds = rrb.VisualBounds2D(x_range=[0, width], y_range=[0, height])
    cameras = rrb.Vertical(*(
        rrb.Spatial2DView(origin=f"camera/{side}", name=f"{side} camera, paths",
                          visual_bounds=bounds)
        for side in CAMERAS
    ))
    signals = rrb.Vertical(
        rrb.TimeSeriesView(origin="steer", name="steer (0 left, 1 right)"),
        rrb.TimeSeriesView(origin="motor", name="motor (0.5 stop)"),
        rrb.StateTimelineView(origin="modes", name="modes and corrections"),
        row_shares=[2, 2, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(cameras, signals, column_shares=[1, 1]),
        rrb.TimePanel(timeline=FRAME),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
    )


def _time_columns(run: Run, frames: np.ndarray) -> list[rr.TimeColumn]:
    t = np.asarray(run.timestamps, dtype=np.float64)
    return [
        rr.TimeColumn(FRAME, sequence=frames),
        rr.TimeColumn(TIME, duration=t[frames] - t[0]),  # seconds since the first frame
    ]


def _log_images(rec: rr.RecordingStream, run: Run,
                progress: Callable[[float], None] | None) -> None:
    """Both cameras' frames as JPEG, the stored bytes (re-encoded only for raw runs)."""
    n = len(run)
    for side in CAMERAS:
        rec.log(f"camera/{side}", rr.EncodedImage.from_fields(media_type="image/jpeg"), static=True)
    for start in range(0, n, IMAGE_BLOCK):
        frames = np.arange(start, min(start + IMAGE_BLOCK, n))
        for side in CAMERAS:
            jpegs = [run.jpeg(int(i), side) for i in frames]
            sizes = np.fromiter(map(len, jpegs), dtype=np.int32, count=len(jpegs))
            offsets = np.concatenate(([0], np.cumsum(sizes, dtype=np.int64))).astype(np.int32)
            values = pa.array(np.frombuffer(b"".join(jpegs), dtype=np.uint8))
            blobs = pa.ListArray.from_arrays(pa.array(offsets), values, type=BLOB_TYPE)
            rec.send_columns(
                f"camera/{side}", indexes=_time_columns(run, frames),
                columns=rr.EncodedImage.columns(blob=blobs), strict=True,
            )
        if progress is not None:
            progress(frames[-1] / max(n - 1, 1))


def _log_series(rec: rr.RecordingStream, run: Run, signal: str, name: str,
                frames: np.ndarray, values: np.ndarray, color: tuple[int, int, int]) -> None:
    path = f"{signal}/{entity_part(name)}"
    rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[1.5]), static=True)
    rec.send_columns(path, indexes=_time_columns(run, frames),
                     columns=rr.Scalars.columns(scalars=values.astype(np.float64)), strict=True)


def _log_controls(rec: rr.RecordingStream, run: Run) -> None:
    """The recorded steer and motor, the ground truth every prediction is compared with."""
    frames = np.arange(len(run))
    _log_series(rec, run, "steer", GROUND_TRUTH, frames, run.steer, GT_COLOR)
    _log_series(rec, run, "motor", GROUND_TRUTH, frames, run.motor, GT_COLOR)


def _log_prediction(rec: rr.RecordingStream, run: Run, name: str, pred: np.ndarray,
                    color: tuple[int, int, int], stride: int) -> None:
    """A model's first predicted steer and motor, drawn at the frame they predict.

    A moment at frame t predicts frame t + stride first, so the value is logged there and the
    curve lies over the ground truth it should match; a lag or a bias is then plain to see.
    """
    moments = np.flatnonzero(np.isfinite(pred).all(axis=1))
    frames = moments + stride
    keep = frames < len(run)
    steer, motor = split_prediction(pred[moments[keep]])  # (F, 10) each
    _log_series(rec, run, "steer", name, frames[keep], steer[:, 0], color)
    _log_series(rec, run, "motor", name, frames[keep], motor[:, 0], color)


def _strip_column(uv: np.ndarray, ok: np.ndarray) -> tuple[pa.Array, np.ndarray]:
    """Pixel paths (F, P, 2) with masks (F, P) -> one arrow array of strips, and per-frame counts.

    Built in arrow directly (one strip per frame, its visible points): the SDK's converter
    takes about 80 us a strip, which is most of an export's time at 10,000 frames per series.
    A frame with fewer than two visible points gets no strip (count 0), so it draws nothing.
    """
    counts = ok.sum(axis=1)  # (F,)
    drawn = counts >= 2
    points = uv[drawn][ok[drawn]].astype(np.float32)  # (K, 2) in frame order
    offsets = np.concatenate(([0], np.cumsum(counts[drawn]))).astype(np.int32)
    xy = pa.FixedSizeListArray.from_arrays(pa.array(points.reshape(-1)), type=VEC2_TYPE)
    strips = pa.ListArray.from_arrays(pa.array(offsets), xy, type=STRIP_TYPE)
    return strips, drawn.astype(np.int64)


def _log_paths(rec: rr.RecordingStream, run: Run, name: str, frames: np.ndarray,
               steer: np.ndarray, motor: np.ndarray, color: tuple[int, int, int],
               stride: int) -> None:
    """Paths on the ground from (F, 10) steer and motor, drawn into both camera images."""
    geo = run_geometry(run, stride)
    paths = predict_paths(steer, motor, car=geo.car, dt=geo.dt)  # (F, 11, 2) metres
    for side in CAMERAS:
        uv, ok = image_strips(paths, geo.camera, side)  # (F, 11, 2) pixels, (F, 11)
        strips, lengths = _strip_column(uv, ok)
        path = f"camera/{side}/path/{entity_part(name)}"
        rec.log(path, rr.LineStrips2D.from_fields(colors=[color], radii=PATH_RADIUS), static=True)
        cols = rr.LineStrips2D.columns(strips=strips)
        rec.send_columns(path, indexes=_time_columns(run, frames),
                         columns=cols.partition(lengths), strict=True)


def _log_modes(rec: rr.RecordingStream, run: Run, behavioral: np.ndarray) -> None:
    """Behavioral and operation modes, and corrections, as lanes that change at segment starts."""
    for lane, values, names, colors in (
        ("behavioral", behavioral, run.behavioral_names, BEHAVIORAL_COLORS),
        ("operation", run.operation, run.operation_names, OPERATION_COLORS),
    ):
        rgba = np.array([colors.get(n, 0xBDBDBDFF) for n in names], dtype=np.uint32)
        rec.log(f"modes/{lane}", rr.StateConfiguration(values=list(names), colors=rgba),
                static=True)
        segments = to_segments(values)
        frames = np.array([s.start for s in segments], dtype=np.int64)
        rec.send_columns(f"modes/{lane}", indexes=_time_columns(run, frames),
                         columns=rr.StateChange.columns(state=[names[s.value] for s in segments]),
                         strict=True)
    rgba = np.array([OPERATION_COLORS["correctional"]], dtype=np.uint32)
    rec.log("modes/correction", rr.StateConfiguration(values=[CORRECTION], colors=rgba),
            static=True)
    corrected = np.asarray(run.operation) == OperationMode.CORRECTIONAL
    segments = to_segments(corrected.astype(np.uint8))
    frames = np.array([s.start for s in segments], dtype=np.int64)
    states = [CORRECTION if s.value else "" for s in segments]  # "" ends a lane segment
    rec.send_columns("modes/correction", indexes=_time_columns(run, frames),
                     columns=rr.StateChange.columns(state=states), strict=True)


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
            progress: Callable[[float], None] | None = None, stride: int = STRIDE) -> None:
    """Log a whole run, and (N, 20) predictions per model (NaN rows: no moment), to `rec`.

    `behavioral` is the effective per-frame behavioral modes (labels applied); None reads the
    run's labels. `stride` is the frames between a moment's values (the models' training
    stride). Sends the blueprint too, so whatever sink `rec` has shows the intended layout.
    `progress` gets the fraction done, as the images (most of the work) are sent.
    """
    with Run(run_path) as run:
        preds, behavioral = _check_inputs(run, predictions, behavioral)
        rec.send_recording_name(Path(run_path).stem)
        rec.send_property("run", rr.AnyValues(run_id=run.run_id, file=Path(run_path).name,
                                              frames=len(run), models=",".join(preds)))
        rec.send_blueprint(make_blueprint(run.width, run.height))
        _log_modes(rec, run, behavioral)
        _log_controls(rec, run)
        all_frames = np.arange(len(run))
        steer, motor = future_controls(run.steer, run.motor, stride)  # (N, 10) each
        _log_paths(rec, run, GROUND_TRUTH, all_frames, steer, motor, GT_COLOR, stride)
        for i, (name, pred) in enumerate(preds.items()):
            _log_prediction(rec, run, name, pred, series_color(i), stride)
            moments = np.flatnonzero(np.isfinite(pred).all(axis=1))
            p_steer, p_motor = split_prediction(pred[moments])  # (F, 10) each
            _log_paths(rec, run, name, moments, p_steer, p_motor, series_color(i), stride)
        _log_images(rec, run, progress)


# ----------------------------------------------------------------------------------- export


def export_rrd(run_path: Path, out_path: Path, *, predictions: Predictions | None = None,
               behavioral: np.ndarray | None = None,
               progress: Callable[[float], None] | None = None, overwrite: bool = False,
               stride: int = STRIDE) -> Path:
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
                stride=stride)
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
    fsync_dir(out.parent)
    return out


# ---------------------------------------------------------------------------- live service


def _url_host(host: str) -> str:
    if host in ("0.0.0.0", ""):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    return f"[{host}]" if ":" in host else host


def pick_port(host: str, port: int, what: str) -> int:
    """`port` if free (0: a free one the OS picks); a taken explicit port raises PortInUseError."""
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


def rerun_executable() -> Path:
    """The `rerun` binary of the installed rerun-sdk wheel (it carries the web viewer files)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.exists():
        raise RerunViewError(f"no rerun binary at {exe}; reinstall rerun-sdk")
    return exe


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the web viewer host ends when this process ends, even if it is killed."""
    with contextlib.suppress(Exception):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class RerunService:
    """The live Rerun view beside the web page: gRPC and web viewer, both on `host` only.

    Each `show_run` logs the run into a new recording with its own `GrpcServerSink`, and
    `viewer_url` changes to point at it: a viewer opening that URL sees that run alone, never an
    earlier one (a gRPC server hands every recording it holds to each new viewer, and the web
    viewer opens the first). The web page reloads its iframe when `viewer_url` (or
    `generation`) changes. The gRPC port asked for is used whenever it is free; while a viewer
    is still connected to the previous server (the port stays bound until it leaves), the new
    server takes a free port instead.
    """

    def __init__(self, host: str = "127.0.0.1", grpc_port: int = 0, web_port: int = 0, *,
                 server_memory_limit: str = "2GiB", start_timeout: float = 20.0) -> None:
        self.host = host
        self._ports = (grpc_port, web_port)
        self.grpc_port, self.web_port = grpc_port, web_port
        self.server_memory_limit = server_memory_limit
        self.start_timeout = start_timeout
        self.generation = 0  # bumped by every show_run
        self.current_run: Path | None = None
        self._rec: rr.RecordingStream | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._log = None
        self._lock = threading.Lock()

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{_url_host(self.host)}:{self.grpc_port}/proxy"

    @property
    def viewer_url(self) -> str:
        """The URL an iframe opens: the offline web viewer, pointed at our gRPC server."""
        # persist=0: the viewer keeps no state of its own, so our blueprint always applies
        grpc = quote(self.grpc_url, safe="")
        return f"http://{_url_host(self.host)}:{self.web_port}/?url={grpc}&persist=0&hide_welcome_screen"

    def start(self) -> None:
        """Bind both ports (PortInUseError if an explicit one is taken) and wait until served."""
        with self._lock:
            if self._proc is not None:
                return
            grpc_port = pick_port(self.host, self._ports[0], "Rerun gRPC")
            self.web_port = pick_port(self.host, self._ports[1], "Rerun web viewer")
            self._serve(self._welcome_recording(), grpc_port)
            self._start_web_viewer()

    def _welcome_recording(self) -> rr.RecordingStream:
        rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        rec.send_recording_name("no run selected")
        rec.log("help", rr.TextDocument("Select a run in the multinet-view page."), static=True)
        return rec

    def _next_port(self) -> int:
        """The asked-for gRPC port if it is free again, else a free one."""
        try:
            return pick_port(self.host, self._ports[0], "Rerun gRPC")
        except PortInUseError:
            return pick_port(self.host, 0, "Rerun gRPC")

    def _serve(self, rec: rr.RecordingStream, port: int) -> None:
        """Serve `rec` from a new gRPC server on `port`; the previous server stops serving."""
        origins = [f"http://{_url_host(self.host)}:{self.web_port}",
                   f"http://localhost:{self.web_port}"]
        rec.set_sinks(rr.GrpcServerSink(
            bind_ip=self.host, port=port,
            server_memory_limit=self.server_memory_limit, cors_allow_origin=origins))
        self._wait_listening(port, "Rerun gRPC server")
        old, self._rec, self.grpc_port = self._rec, rec, port
        if old is not None:  # its server ends once the last viewer on it goes
            with contextlib.suppress(Exception):
                old.flush(timeout_sec=5.0)
            old.disconnect()

    def _wait_listening(self, port: int, what: str) -> None:
        deadline = time.monotonic() + self.start_timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(
                    (_url_host(self.host).strip("[]"), port), timeout=0.5):
                return
            time.sleep(0.05)
        raise RerunViewError(f"{what} did not start listening on {self.host}:{port}")

    def _start_web_viewer(self) -> None:
        self._log = tempfile.TemporaryFile()
        cmd = [str(rerun_executable()), "--serve-web", "--bind", self.host,
               "--web-viewer-port", str(self.web_port), self.grpc_url]
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        url = f"http://{_url_host(self.host)}:{self.web_port}/"
        deadline = time.monotonic() + self.start_timeout
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                self._log.seek(0)
                tail = self._log.read()[-600:].decode(errors="replace").strip()
                self._stop_locked()
                raise RerunViewError(f"the Rerun web viewer exited at start: {tail}")
            with contextlib.suppress(OSError):
                with urllib.request.urlopen(url, timeout=1.0) as r:  # noqa: S310 - our own URL
                    if r.status == 200:
                        return
            time.sleep(0.1)
        self._stop_locked()
        raise RerunViewError(f"the Rerun web viewer did not answer at {url}")

    def show_run(self, run_path: Path, *, predictions: Predictions | None = None,
                 behavioral: np.ndarray | None = None, stride: int = STRIDE) -> None:
        """Replace what the viewer shows with this run (and predictions)."""
        rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        # logged into the new recording's buffer first: the old run stays on show meanwhile
        log_run(run_path, rec, predictions=predictions, behavioral=behavioral, stride=stride)
        with self._lock:
            if self._proc is None:
                raise RerunViewError("the Rerun view is not started; call start() first")
            old = self._rec
            if old is not None:  # free the asked-for port first when no viewer holds it
                with contextlib.suppress(Exception):
                    old.flush(timeout_sec=5.0)
                old.disconnect()
                self._rec = None
            self._serve(rec, self._next_port())
            self.generation += 1
            self.current_run = Path(run_path)

    def stop(self) -> None:
        with self._lock:
            self._stop_locked()

    def _stop_locked(self) -> None:
        if self._rec is not None:
            with contextlib.suppress(Exception):
                self._rec.disconnect()
            self._rec = None
        if self._proc is not None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._proc = None
        if self._log is not None:
            self._log.close()
            self._log = None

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
    "PortInUseError",
    "RerunService",
    "RerunViewError",
    "export_rrd",
    "log_run",
    "make_blueprint",
    "pick_port",
]
