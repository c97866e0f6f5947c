"""What a live drive shows: the web page's frames, a live Rerun recording and the viser scene.

`LiveViews` runs on its own thread beside the session's control loop and never slows it: it
waits for the session's `new_frame` event, takes the newest frame, and skips any it missed.
Per published frame it encodes the left camera as JPEG, computes the predicted 10-step path
(the one kinematic bicycle of `multinet.trajectory`, from the model's 10 steer and 10 motor
values and the car's speed), projects it into the image, and
- keeps `web`, the newest `(frame, message, jpeg)` the page's WebSocket senders pass on;
- logs to a live Rerun recording through the one recording writer of recorded runs
  (`viewer.rerun_recording`: the same entities with the same meaning as a replay of the run
  it records), which the API streams over HTTP on its own port to the web viewer at
  `rerun_url`; the stream and its file end with the drive;
- moves the car in viser (at most `VISER_HZ`), with the predicted path and the driven path,
  through the scene builder and node names of a recorded run (`viewer.viser_view.ViserScene`),
  holding the scene while the drive runs; when the drive ends, every view it opened is closed
  and viser goes back to the page's selection.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from multinet.modes import BEHAVIORAL_NAMES, OPERATION_NAMES, OperationMode
from multinet.moments import N_STEPS, target_frames
from multinet.runs import CAMERAS, encode_jpeg
from multinet.sim import DT
from multinet.trajectory import (
    image_strips,
    predict_paths,
    predicted_path,
    project_to_image,
)
from viewer import palette
from viewer.live_drive import PERSON, LiveFrame, LiveSession
from viewer.paths import STRIDE
from viewer.rerun_recording import (
    APP_ID,
    CORRECTION,
    GROUND_TRUTH,
    RecordingWriter,
    first_prediction_frames,
    release_closed_recordings,
)
from viewer.rerun_view import viewer_page

log = logging.getLogger("multinet_view.live_views")
VISER_HZ = 10.0  # viser scene updates per second (each goes to every open page)
TRACE_EVERY = 15  # frames between updates of the driven path
TRACE_STEP, TRACE_POINTS = 5, 600  # the driven path keeps every 5th frame, the last 100 s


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
        "disagreement": None if frame.disagreement is None else float(f"{frame.disagreement:.4g}"),
        "cue": frame.cue,
        "height": session.camera.height,
    }


class LiveRerun:
    """A live drive's Rerun recording, written through the one writer of recorded runs.

    Same entities, same meaning as `viewer.rerun_view.log_run` of the run the drive records:
    frames, `steer/ground_truth` and `motor/ground_truth` (the actuated values), the model's
    first predicted value at the frame it belongs to (t + stride), its path at the moment's
    frame, the ground-truth path once the next 10 frames are known, and the mode lanes.
    `files` are where it is written: the stream the API serves (`stream`, from
    `RerunService.open_live`) and/or an .rrd to keep.
    """

    def __init__(self, model: str, *, files: list[Path], stream: Any = None, service: Any = None,
                 stride: int = STRIDE, color: str | None = None) -> None:
        self.model, self.stride, self.stream, self._service = model, stride, stream, service
        self.color = color or palette.model_colors([model])[model]
        self.rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        self.rec.set_sinks(*(rr.FileSink(str(p)) for p in files))
        self.writer = RecordingWriter(self.rec, rows=True)  # batched by rr.log
        self._last: tuple[str, str, bool] | None = None
        self._history: deque[tuple[int, float, float, float]] = deque(
            maxlen=N_STEPS * stride + 1)  # (frame, seconds, steer, motor) of recent frames
        self._closed = False

    @property
    def url(self) -> str | None:
        return viewer_page(self.stream.url, follow=True) if self.stream is not None else None

    def log_layout(self, session: LiveSession) -> None:
        """What does not change: the blueprint, the lanes' and series' names and colours."""
        cam, w = session.camera, self.writer
        w.log_layout(f"live {session.name}", cam.width, cam.height)
        self.rec.send_property("run", rr.AnyValues(file=session.out_path.name, models=self.model))
        w.log_lanes(BEHAVIORAL_NAMES, OPERATION_NAMES)
        w.log_series_style(GROUND_TRUTH, palette.GROUND_TRUTH)
        w.log_series_style(self.model, self.color)

    def log_frame(self, frame: LiveFrame, jpegs: tuple[bytes, bytes], session: LiveSession) -> None:
        """One frame's rows: columns of one row through the same writer as a replay."""
        t, w = frame.tick, self.writer
        f, sec = np.array([t.frame]), np.array([frame.t])
        for side, jpeg in zip(CAMERAS, jpegs, strict=True):
            w.log_images(side, f, sec, [jpeg])
        w.log_scalars("steer", GROUND_TRUTH, f, sec, [t.steer])
        w.log_scalars("motor", GROUND_TRUTH, f, sec, [t.motor])
        if t.prediction is not None:
            pred = np.asarray(t.prediction, dtype=np.float64)  # (20,) of the moment at t
            at = first_prediction_frames(f, self.stride)  # the rule, k = 0
            later = sec + self.stride * DT
            w.log_scalars("steer", self.model, at, later, pred[:1])
            w.log_scalars("motor", self.model, at, later, pred[N_STEPS:N_STEPS + 1])
            self._log_path(self.model, f, sec, pred[None, :N_STEPS], pred[None, N_STEPS:],
                           session)
        self._log_modes(f, sec, t.operation, t.behavioral.name.lower())
        self._log_ground_truth_path(t.frame, frame.t, t.steer, t.motor, session)

    def _log_path(self, series: str, f: np.ndarray, sec: np.ndarray, steer: np.ndarray,
                  motor: np.ndarray, session: LiveSession) -> None:
        paths = predict_paths(steer, motor, car=session.car, dt=self.stride * DT)  # (1, 11, 2)
        for side in CAMERAS:
            uv, ok = image_strips(paths, session.camera, side)
            self.writer.log_paths(side, series, f, sec, uv, ok)

    def _log_ground_truth_path(self, frame: int, sec: float, steer: float, motor: float,
                               session: LiveSession) -> None:
        """The path the actuated next 10 values drove, for the moment 10 strides ago.

        Views skip frames when busy; a moment whose targets were not all published gets none.
        """
        self._history.append((frame, sec, steer, motor))
        m_frame, m_sec = self._history[0][0], self._history[0][1]
        by_frame = {h[0]: h for h in self._history}
        targets = target_frames(m_frame, self.stride)
        if not all(int(k) in by_frame for k in targets):
            return
        rows = [by_frame[int(k)] for k in targets]
        self._log_path(GROUND_TRUTH, np.array([m_frame]), np.array([m_sec]),
                       np.array([[r[2] for r in rows]]), np.array([[r[3] for r in rows]]),
                       session)

    def _log_modes(self, f: np.ndarray, sec: np.ndarray, operation: OperationMode,
                   behavioral: str) -> None:
        now = (operation.name.lower(), behavioral, operation == OperationMode.CORRECTIONAL)
        last = self._last or ("", "", None)
        if now[0] != last[0]:
            self.writer.log_states("operation", f, sec, [now[0]])
        if now[1] != last[1]:
            self.writer.log_states("behavioral", f, sec, [now[1]])
        if now[2] != last[2]:
            self.writer.log_states("correction", f, sec, [CORRECTION if now[2] else ""])
        self._last = now

    def close(self) -> None:
        """Flush and close the files; the served stream ends (no listener, no file, remains)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.rec.flush(timeout_sec=2.0)
        with contextlib.suppress(Exception):
            self.rec.disconnect()
        self.rec = self.writer = None  # type: ignore[assignment] - closed for good
        release_closed_recordings()  # its threads end now, not with the server
        if self._service is not None and self.stream is not None:
            self._service.close_live(self.stream)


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
        stream = None
        colors = self._services.model_colors() if self._services is not None else {}
        try:
            if r is not None and hasattr(r, "open_live"):
                stream = r.open_live()
            files = [p for p in (stream.path if stream else None, self.rerun_file) if p]
            if files:  # the model in its workspace colour, as on the page and in viser
                self.rerun = LiveRerun(model, files=files, stream=stream, service=r,
                                       color=colors.get(model))
                self.rerun.log_layout(s)
        except Exception as e:  # noqa: BLE001 - a view that fails leaves the drive running
            if stream is not None:
                r.close_live(stream)
            self.rerun, self.reasons["rerun"] = None, f"Rerun: {e}"
        if self._viser_scene is not None and getattr(self._viser_scene, "server", None):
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
        shown_pixels = None  # the page's overlay (Rerun draws its own paths: LiveRerun)
        if path is not None:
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
        if self.rerun is not None:
            self.rerun.log_frame(frame, (jpeg_left, encode_jpeg(t.right, 80)), s)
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


__all__ = ["LiveRerun", "LiveViews", "LiveViser", "predicted_path",
           "web_message"]
