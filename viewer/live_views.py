"""What a live drive shows: the web page's frames, a live Rerun recording and the viser scene.

`LiveViews` runs on its own thread beside the session's control loop and never slows it: it
waits for the session's `new_frame` event, takes the newest frame, and skips any it missed.
Per published frame it encodes the left camera as JPEG, computes the predicted 10-step path
(the one kinematic bicycle of `multinet.trajectory`, from the model's 10 steer and 10 motor
values and the car's speed), projects it into the image, and
- keeps `web`, the newest `(frame, message, jpeg)` the page's WebSocket senders pass on;
- logs to a live Rerun recording served by its own gRPC server on 127.0.0.1 (the server's
  Rerun web viewer opens it at `rerun_url`): both cameras with the predicted path, steer and
  motor (actuated and predicted), the operation and behavioral modes as lanes, and a 3D world
  with the car, its predicted path and the driven path;
- moves the car in viser (at most `VISER_HZ`), with the predicted path and the driven path,
  through the scene builder and node names of a recorded run (`viewer.viser_view.ViserScene`),
  holding the scene while the drive runs; when the drive ends, every view it opened is closed
  and viser goes back to the page's selection.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from multinet.modes import BEHAVIORAL_NAMES, OPERATION_NAMES, OperationMode
from multinet.runs import encode_jpeg
from multinet.sim import DT
from multinet.trajectory import CarParams, predict_path, project_to_image
from viewer.live_drive import PERSON, LiveFrame, LiveSession
from viewer.paths import series_color
from viewer.rerun_view import (
    APP_ID,
    BEHAVIORAL_COLORS,
    CORRECTION,
    FRAME,
    OPERATION_COLORS,
    PATH_RADIUS,
    TIME,
    entity_part,
    pick_port,
)

log = logging.getLogger("multinet_view.live_views")
VISER_HZ = 10.0  # viser scene updates per second (each goes to every open page)
TRACE_EVERY = 15  # frames between updates of the driven path
TRACE_STEP, TRACE_POINTS = 5, 600  # the driven path keeps every 5th frame, the last 100 s
CAR_COLOR, TRACE_COLOR, EDGE_COLOR = (200, 40, 40), (255, 255, 255), (90, 90, 90)
SHRUB_COLOR, OBSTACLE_COLOR = (50, 120, 50), (255, 120, 0)
CAR_HEIGHT = 0.15  # metres


def predicted_path(
    prediction: np.ndarray | None, speed: float, car: CarParams
) -> np.ndarray | None:
    """The model's 10 steer and 10 motor values -> (11, 2) car-frame metres, from this speed."""
    if prediction is None:
        return None
    return predict_path(prediction[:10], prediction[10:], car=car, dt=DT, speed0=speed)


def to_world(xy: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Car-frame points (K, 2) -> world (K, 2) for the car at (x, y, yaw)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack([pose[0] + c * xy[:, 0] - s * xy[:, 1],
                            pose[1] + s * xy[:, 0] + c * xy[:, 1]])


def web_message(frame: LiveFrame, session: LiveSession, pixels: list | None) -> dict[str, Any]:
    """The JSON the page gets for a frame (the JPEG follows as a binary message)."""
    t = frame.tick
    return {
        "type": "tick", "frame": t.frame, "t": round(frame.t, 3),
        "operation": t.operation.name.lower(), "behavioral": t.behavioral.name.lower(),
        "steer": round(t.steer, 4), "motor": round(t.motor, 4), "speed": round(t.speed, 3),
        "pose": [round(v, 3) for v in t.pose], "takeover": t.takeover,
        "prediction": None if t.prediction is None else [round(float(v), 4) for v in t.prediction],
        "pixels": pixels, "autonomy": None if frame.autonomy is None else round(frame.autonomy, 2),
        "corrections": frame.corrections, "input_seq": frame.input_seq,
        "rate_hz": round(frame.rate_hz, 2), "jitter_ms": round(frame.jitter_ms, 2),
        "actuated_at": round(frame.wall, 6), "prediction_age": frame.prediction_age,
        "model": session.config.model, "width": session.camera.width,
        "height": session.camera.height,
    }


class LiveRerun:
    """A live recording of one session, served by its own gRPC server on `host` (the server's
    Rerun web viewer, on `web_port`, opens it) and, with `save_to`, written to an .rrd too."""

    def __init__(self, model: str, *, host: str | None = None, web_port: int = 0,
                 save_to: Path | None = None) -> None:
        self.host, self.web_port, self.model = host, web_port, model
        self.grpc_port = pick_port(host, 0, "Rerun gRPC (live drive)") if host else 0
        self.rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        sinks: list[Any] = []
        if host:
            origins = [f"http://{host}:{web_port}", f"http://localhost:{web_port}"]
            sinks.append(rr.GrpcServerSink(bind_ip=host, port=self.grpc_port,
                                           server_memory_limit="512MiB",
                                           cors_allow_origin=origins))
        if save_to is not None:
            sinks.append(rr.FileSink(str(save_to)))
        self.rec.set_sinks(*sinks)
        self._last: tuple[str, str, bool] | None = None

    @property
    def url(self) -> str | None:
        if not self.host:
            return None
        grpc = quote(f"rerun+http://{self.host}:{self.grpc_port}/proxy", safe="")
        return f"http://{self.host}:{self.web_port}/?url={grpc}&persist=0&hide_welcome_screen"

    def log_world(self, session: LiveSession) -> None:
        """What does not change: the blueprint, the lanes' names and colours, the world."""
        rec, cam, w = self.rec, session.camera, session.world
        rec.send_recording_name(f"live {session.name}")
        rec.send_blueprint(live_blueprint(cam.width, cam.height))
        for lane, names, colors in (("behavioral", BEHAVIORAL_NAMES, BEHAVIORAL_COLORS),
                                    ("operation", OPERATION_NAMES, OPERATION_COLORS)):
            rgba = np.array([colors.get(n, 0xBDBDBDFF) for n in names], dtype=np.uint32)
            rec.log(f"modes/{lane}", rr.StateConfiguration(values=list(names), colors=rgba),
                    static=True)
        rec.log("modes/correction", rr.StateConfiguration(
            values=[CORRECTION], colors=np.array([OPERATION_COLORS["correctional"]], np.uint32)),
            static=True)
        series = (("actuated", (230, 230, 230)), (entity_part(self.model), series_color(0)))
        for part, color in series:
            for signal in ("steer", "motor"):
                rec.log(f"{signal}/{part}", rr.SeriesLines(colors=[color], names=[part]),
                        static=True)
        d = w.to_datasets()
        c, hw = np.asarray(d["world/centerline"]), np.asarray(d["world/half_width"])
        tangent = np.gradient(c, axis=0)
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
        edges = [np.column_stack([c + sign * normal * hw[:, None], np.zeros(len(c))])
                 for sign in (1, -1)]
        rec.log("world/edges", rr.LineStrips3D(edges, colors=[EDGE_COLOR]), static=True)
        shrubs, obstacles = np.asarray(d["world/shrubs"]), np.asarray(d["world/obstacles"])
        rec.log("world/shrubs", rr.Points3D(np.column_stack([shrubs[:, :2], np.zeros(len(shrubs))]),
                                            radii=shrubs[:, 2], colors=[SHRUB_COLOR]), static=True)
        rec.log("world/obstacles", rr.Points3D(
            np.column_stack([obstacles[:, :2], np.zeros(len(obstacles))]),
            radii=obstacles[:, 2] / 2, colors=[OBSTACLE_COLOR]), static=True)

    def log_frame(self, frame: LiveFrame, jpegs: tuple[bytes, bytes], pixels: list[np.ndarray],
                  world_path: np.ndarray | None, trace: np.ndarray | None,
                  car: CarParams) -> None:
        rec, t = self.rec, frame.tick
        rec.set_time(FRAME, sequence=t.frame)
        rec.set_time(TIME, duration=frame.t)
        part = entity_part(self.model)
        for side, jpeg, uv in zip(("left", "right"), jpegs, pixels, strict=True):
            rec.log(f"camera/{side}", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
            if len(uv) >= 2:
                rec.log(f"camera/{side}/path/{part}",
                        rr.LineStrips2D([uv], colors=[series_color(0)], radii=PATH_RADIUS))
        rec.log("steer/actuated", rr.Scalars(t.steer))
        rec.log("motor/actuated", rr.Scalars(t.motor))
        if t.prediction is not None:
            rec.log(f"steer/{part}", rr.Scalars(float(t.prediction[9])))
            rec.log(f"motor/{part}", rr.Scalars(float(t.prediction[19])))
        self._log_modes(t.operation, t.behavioral.name.lower())
        x, y, yaw = t.pose
        rec.log("world/car", rr.Boxes3D(
            centers=[[x, y, CAR_HEIGHT / 2]],
            half_sizes=[[car.length_m / 2, car.width_m / 2, CAR_HEIGHT / 2]],
            quaternions=[rr.Quaternion(xyzw=[0, 0, math.sin(yaw / 2), math.cos(yaw / 2)])],
            colors=[CAR_COLOR]))
        if world_path is not None:
            rec.log("world/predicted", rr.LineStrips3D(
                [np.column_stack([world_path, np.full(len(world_path), 0.03)])],
                colors=[series_color(0)]))
        if trace is not None and len(trace) >= 2:
            rec.log("world/driven", rr.LineStrips3D(
                [np.column_stack([trace, np.full(len(trace), 0.02)])], colors=[TRACE_COLOR]))

    def _log_modes(self, operation: OperationMode, behavioral: str) -> None:
        now = (operation.name.lower(), behavioral, operation == OperationMode.CORRECTIONAL)
        last = self._last or ("", "", None)
        if now[0] != last[0]:
            self.rec.log("modes/operation", rr.StateChange(state=[now[0]]))
        if now[1] != last[1]:
            self.rec.log("modes/behavioral", rr.StateChange(state=[now[1]]))
        if now[2] != last[2]:
            self.rec.log("modes/correction", rr.StateChange(state=[CORRECTION if now[2] else ""]))
        self._last = now

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.rec.flush(timeout_sec=2.0)
        with contextlib.suppress(Exception):
            self.rec.disconnect()


def live_blueprint(width: int, height: int) -> rrb.Blueprint:
    """Cameras with the predicted path; the world from above; steer, motor and mode lanes."""
    bounds = rrb.VisualBounds2D(x_range=[0, width], y_range=[0, height])
    cameras = rrb.Vertical(*(rrb.Spatial2DView(origin=f"camera/{side}", name=f"{side} camera",
                                               visual_bounds=bounds) for side in ("left", "right")))
    signals = rrb.Vertical(
        rrb.TimeSeriesView(origin="steer", name="steer (0 left, 1 right)"),
        rrb.TimeSeriesView(origin="motor", name="motor (0.5 stop)"),
        rrb.StateTimelineView(origin="modes", name="who drives, behavioral mode"),
        row_shares=[2, 2, 1])
    return rrb.Blueprint(
        rrb.Horizontal(cameras, rrb.Spatial3DView(origin="world", name="world"), signals,
                       column_shares=[1, 2, 1]),
        rrb.TimePanel(timeline=FRAME, state="collapsed"),
        rrb.SelectionPanel(state="collapsed"), rrb.BlueprintPanel(state="collapsed"))


class LiveViser:
    """The session in the server's viser scene, through the scene builder a recorded run
    uses (`viewer.viser_view.ViserScene`): the same nodes, colours and camera follow.

    The drive holds the scene while it runs (`ViserScene.hold`), so a selection made on the
    page meanwhile waits instead of removing the live car; `close` lets go.
    """

    def __init__(self, scene: Any, colors: dict[str, str] | None = None) -> None:
        self.scene = scene  # viewer.viser_view.ViserScene
        self.colors = colors or {}

    def draw_world(self, session: LiveSession) -> None:
        self.scene.hold(self)
        world = {k.removeprefix("world/"): np.asarray(v)
                 for k, v in session.world.to_datasets().items()}
        self.scene.show_live_world(self, world, world["centerline"][0], car=session.car,
                                   colors=self.colors)

    def update(self, frame: LiveFrame, path: np.ndarray | None, trace: np.ndarray | None,
               model: str | None) -> None:
        """The car at this frame; `path`: the model's predicted path in the car's frame."""
        from viewer.viser_view import MomentPaths

        t = frame.tick
        predicted = {model or PERSON: path} if path is not None else {}
        lead = None if t.lead is None else np.asarray(t.lead, dtype=np.float64)
        self.scene.show_live_moment(self, MomentPaths(np.asarray(t.pose, dtype=np.float64),
                                                      None, predicted, lead), trace)

    def close(self) -> None:
        self.scene.release(self)


class LiveViews:
    """The thread that feeds a session's frames to the page, Rerun and viser, newest first."""

    def __init__(self, session: LiveSession, *, rerun: Any = None, viser: Any = None,
                 services: Any = None, rerun_file: Path | None = None) -> None:
        """`rerun` and `viser`: the server's services, or `services` (viewer.viewers.
        ViewServices), asked once the world is ready (the viewers start in the background).
        `rerun_file`: also write the live recording there (.rrd)."""
        self.session = session
        self.rerun_file = rerun_file
        self._services = services
        self.web: tuple[int, dict[str, Any], bytes] | None = None  # the page's newest frame
        self.published = 0  # frames shown (the rest were skipped: views never hold the loop)
        self.rerun: LiveRerun | None = None
        self.viser: LiveViser | None = None
        self.reasons: dict[str, str] = {}
        self._rerun_service, self._viser_scene = rerun, viser
        self._trace: list[tuple[float, float]] = []
        self._viser_trace_at = -TRACE_EVERY  # the frame the driven path was last drawn in viser
        self._listeners: set[Callable[[], None]] = set()  # told of each new `web` frame
        self._stop = threading.Event()
        self._close_lock, self._closed = threading.Lock(), False
        self._thread = threading.Thread(target=self._run, name="live-views", daemon=True)

    @property
    def rerun_url(self) -> str | None:
        return self.rerun.url if self.rerun is not None else None

    def start(self) -> None:
        self._thread.start()

    def listen(self, fn: Callable[[], None]) -> None:
        """Call `fn` (from this thread: it must only hand over, e.g. call_soon_threadsafe)
        whenever a new frame is in `web`, so a WebSocket sends it without polling."""
        self._listeners.add(fn)

    def unlisten(self, fn: Callable[[], None]) -> None:
        self._listeners.discard(fn)

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self.session.new_frame.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._close_views()

    def _attach(self) -> None:
        """Open the Rerun recording and draw the world, once the session has generated it."""
        s, model = self.session, self.session.config.model or "person"
        self._find_services()
        r = self._rerun_service
        served = r is not None and getattr(r, "web_port", 0)
        if served or self.rerun_file is not None:
            try:
                self.rerun = LiveRerun(model, host=r.host if served else None,
                                       web_port=r.web_port if served else 0,
                                       save_to=self.rerun_file)
                self.rerun.log_world(s)
            except Exception as e:  # noqa: BLE001 - a view that fails leaves the drive running
                self.rerun, self.reasons["rerun"] = None, f"Rerun: {e}"
        if self._viser_scene is not None and getattr(self._viser_scene, "server", None):
            colors = self._services.model_colors() if self._services is not None else None
            try:
                self.viser = LiveViser(self._viser_scene, colors)
                self.viser.draw_world(s)
            except Exception as e:  # noqa: BLE001
                self._close_viser()
                self.reasons["viser"] = f"viser: {e}"

    def _find_services(self, timeout: float = 30.0) -> None:
        """The server's viewers, waiting (here, not in the drive) while they still start."""
        v = self._services
        if v is None:
            return
        deadline = time.monotonic() + timeout
        while "starting" in (v.rerun.reason, v.viser.reason) and time.monotonic() < deadline:
            if self._stop.wait(0.1):
                return
        self._rerun_service, self._viser_scene = v.rerun.service, v.viser.service

    def _run(self) -> None:
        s, shown, last_viser = self.session, -1, 0.0
        while s.world is None and not s.ended.is_set() and not self._stop.is_set():
            s.new_frame.wait(0.1)
        if s.world is not None:
            self._attach()
        while not self._stop.is_set():
            s.new_frame.wait(0.5)
            s.new_frame.clear()
            frame = s.latest
            if frame is None or frame.tick.frame == shown:
                if s.ended.is_set():
                    break
                continue
            shown = frame.tick.frame
            try:
                last_viser = self._publish(frame, last_viser)
            except Exception:  # noqa: BLE001 - never take the drive down with a view
                log.exception("publishing live frame %d failed", shown)
        self._close_views()

    def _close_views(self) -> None:
        """The drive ended (or the views stop): every listener the views opened is closed,
        and viser goes back to the page's selection. Once: the thread and `stop` both call it."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        if self.rerun is not None:
            self.rerun.close()
        self._close_viser()

    def _close_viser(self) -> None:
        if self.viser is None:
            return
        try:
            self.viser.close()
        finally:
            self.viser = None
            if self._services is not None:
                self._services.refresh()

    def _publish(self, frame: LiveFrame, last_viser: float) -> float:
        s, t = self.session, frame.tick
        car = s.car
        path = predicted_path(t.prediction, t.speed, car)
        pixels: list[np.ndarray] = [np.zeros((0, 2)), np.zeros((0, 2))]
        shown_pixels = None
        if path is not None:
            for i, side in enumerate(("left", "right")):
                uv, ok = project_to_image(path, s.camera, side)
                pixels[i] = uv[ok]
            uv, ok = project_to_image(path, s.camera, "left")
            shown_pixels = [[round(float(u), 1), round(float(v), 1)] if good else None
                            for (u, v), good in zip(uv, ok, strict=True)]
        jpeg_left = encode_jpeg(t.left, 80)
        self.web = (t.frame, web_message(frame, s, shown_pixels), jpeg_left)
        for fn in list(self._listeners):
            fn()
        if t.frame % TRACE_STEP == 0:
            self._trace.append(t.pose[:2])
            del self._trace[:-TRACE_POINTS]
        world_path = to_world(path, t.pose) if path is not None else None
        trace = np.asarray(self._trace) if t.frame % TRACE_EVERY == 0 else None
        if self.rerun is not None:
            self.rerun.log_frame(frame, (jpeg_left, encode_jpeg(t.right, 80)), pixels,
                                 world_path, trace, car)
        now = time.monotonic()
        if self.viser is not None and now - last_viser >= 1.0 / VISER_HZ:
            viser_trace = np.asarray(self._trace) if t.frame - self._viser_trace_at >= \
                TRACE_EVERY else None
            if viser_trace is not None:
                self._viser_trace_at = t.frame
            self.viser.update(frame, path, viser_trace, s.config.model)
            last_viser = now
        self.published += 1
        return last_viser


__all__ = ["LiveRerun", "LiveViews", "LiveViser", "live_blueprint", "predicted_path",
           "web_message"]
