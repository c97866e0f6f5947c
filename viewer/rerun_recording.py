"""The one Rerun recording writer: what a recording of a run holds, for replays and live drives.

A recorded run (`viewer.rerun_view.log_run`, whole columns at once) and a live drive
(`viewer.live_views.LiveRerun`, one row per frame) write through this class, so both have the
same entity paths with the same meaning. That is Rerun's own rule: `send_columns` of N rows and
N `rr.log` calls store the same thing. A replay writes each series in one `send_columns`;
a live drive's writer (`rows=True`) writes each row with `rr.log`, whose batcher merges rows into
a few chunks a second (one `send_columns` chunk per entity and frame made the web viewer ingest
a live stream at a few frames a second). `rr.log` adds Rerun's own `log_time` and `log_tick`
timelines to those rows; `frame` and `time` are the same in both.

Entities, on the timelines `frame` (frame index) and `time` (the run's own capture clock: a
timestamp where the run's times are seconds since the Unix epoch, as imported recordings' are,
else a duration on the run's clock, e.g. seconds since a simulated drive began):
- `camera/left`, `camera/right`: the stereo frames as JPEG (`EncodedImage`);
- `camera/<side>/path/<series>`: the path the series' 10 steer/motor values drive from the
  moment at that frame, projected into the image (`LineStrips2D`);
- `steer/<series>`, `motor/<series>`: `Scalars`. `ground_truth` is the recorded (actuated)
  value; a model's series is its first predicted value placed by the one alignment rule
  (prediction k of the moment at t belongs to frame t + (k+1)*stride,
  `multinet.moments.target_frames`), so it lies over the truth it should match;
- `camera/<side>/counterfactual/<model>/<mode>`: the path the model's 10 values drive from the
  moment at that frame had it been told `mode` (`multinet.counterfactual`: every mode the model
  knows), in the mode's colour; the recorded (effective) mode's path is drawn wider
  (`RECORDED_RADIUS`) than the others (`COUNTERFACTUAL_RADIUS`);
- `modes/behavioral`, `modes/operation`, `modes/correction`: state lanes (`StateChange`); the
  behavioral lane holds the effective labels, and `modes/recorded` (only where a person
  relabelled frames) the behavioral modes as recorded;
- `camera/<side>/saliency/<model>`: when an export asks for it, the model's saliency map of the
  image at t (`multinet.saliency`, the recorded mode, one output) as an RGBA layer over the
  frame: the palette's saliency colour, alpha = how much the pixel mattered (`Image`).
`<series>` is `ground_truth` or a model name (escaped as one path part). Colours come from
`viewer.palette`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from multinet.moments import N_STEPS, target_frames
from multinet.runs import CAMERAS
from viewer import palette

APP_ID = "multinet-view"
FRAME = "frame"  # timeline: frame index, what the web page's timeline shows
TIME = "time"  # timeline: the run's capture time (a timestamp, or a duration on its clock)
EPOCH_S = 1e8  # times at least this large (1973 on) are seconds since the Unix epoch
GROUND_TRUTH = "ground_truth"
CORRECTION = "correction"
LANES = ("behavioral", "operation")
SIGNALS = ("steer", "motor")
PATH_RADIUS = rr.Radius.ui_points(1.5)
COUNTERFACTUAL_RADIUS = rr.Radius.ui_points(0.75)  # a mode the car was not in: thin
RECORDED_RADIUS = rr.Radius.ui_points(2.5)  # the recorded (effective) mode's path: wide
BLOB_TYPE = pa.list_(pa.field("item", pa.uint8(), nullable=False))  # rerun.components.Blob
VEC2_TYPE = pa.list_(pa.field("item", pa.float32(), nullable=False), 2)
STRIP_TYPE = pa.list_(pa.field("item", VEC2_TYPE, nullable=False))  # components.LineStrip2D


def entity_part(name: str) -> str:
    """A model name as one entity path part (names may hold characters Rerun reserves)."""
    return rr.escape_entity_path_part(name)


def series_entity(signal: str, series: str) -> str:
    return f"{signal}/{entity_part(series)}"


def path_entity(side: str, series: str) -> str:
    return f"camera/{side}/path/{entity_part(series)}"


def counterfactual_entity(side: str, model: str, mode: str) -> str:
    return f"camera/{side}/counterfactual/{entity_part(model)}/{entity_part(mode)}"


def first_prediction_frames(moments: np.ndarray, stride: int) -> np.ndarray:
    """Where a moment's first predicted value belongs: t + 1*stride (the alignment rule, k=0)."""
    return target_frames(np.asarray(moments, dtype=np.int64), stride)[..., 0]


def make_blueprint(width: int = 168, height: int = 94) -> rrb.Blueprint:
    """Stereo frames with paths on the left; steer, motor and the mode lanes on the right.

    The camera views are bounded to the image: a path starts under the car, below the frame's
    bottom edge, and without bounds the view would zoom out to show all of it. The play state
    is not the blueprint's (rerun 0.47's time panel blueprint has none): the host page
    (web/rerun/) pauses a replay on the page's moment and makes a live drive follow its newest
    frame, through the viewer's control API.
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


def send_blueprint(rec: rr.RecordingStream, blueprint: rrb.Blueprint) -> None:
    """`rec.send_blueprint(blueprint)`, without its leak.

    In rerun 0.41, `RecordingStream.send_blueprint` logs the blueprint into an in-memory
    blueprint stream that it never closes: each call leaves a RecordingStream and a
    ChunkBatcher thread behind for good (measured: 2 threads per call, 703 of each after five
    minutes of run switches). This does the same steps and closes that stream afterwards.
    """
    import rerun_bindings as bindings

    stream = rr.RecordingStream._from_native(bindings.new_blueprint(
        application_id=APP_ID, make_default=False, make_thread_default=False,
        default_enabled=True))
    try:
        stream.set_time("blueprint", sequence=0)
        blueprint.to_blueprint()._log_to_stream(stream)
        memory = stream.memory_recording()
        bindings.send_blueprint(memory.storage, True, True, recording=rec.to_native())
    finally:
        stream.disconnect()


def release_closed_recordings() -> None:
    """End the threads of recordings nothing refers to any more.

    A disconnected `RecordingStream` that Python has dropped keeps its RecordingStream and
    ChunkBatcher threads in rerun 0.41 until this sweep (`__del__` only disconnects); call it
    after dropping the last reference to a recording.
    """
    import rerun_bindings as bindings

    bindings.flush_and_cleanup_orphaned_recordings()


def strip_column(uv: np.ndarray, ok: np.ndarray) -> tuple[pa.Array, np.ndarray]:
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


class RecordingWriter:
    """Writes a run's streams into one `rr.RecordingStream`, column-wise, row counts free.

    `frames` are frame indices and `seconds` the matching capture times on the run's clock;
    every method takes them as arrays of the rows it writes (one row for a live frame).
    `epoch` makes the `time` timeline a timestamp (seconds since the Unix epoch, shown as dates)
    rather than a duration; one recording uses one kind throughout (`clock_is_epoch`).
    """

    def __init__(self, rec: rr.RecordingStream, *, rows: bool = False,
                 epoch: bool = False) -> None:
        self.rec = rec
        self.rows = rows  # single rows through rr.log (live), not one chunk each
        self.epoch = epoch

    def _time(self, seconds: np.ndarray) -> dict[str, np.ndarray]:
        kind = "timestamp" if self.epoch else "duration"
        return {kind: np.asarray(seconds, dtype=np.float64)}

    def _indexes(self, frames: np.ndarray, seconds: np.ndarray) -> list[rr.TimeColumn]:
        return [rr.TimeColumn(FRAME, sequence=np.asarray(frames, dtype=np.int64)),
                rr.TimeColumn(TIME, **self._time(seconds))]

    def _one_row(self, frames: np.ndarray, seconds: np.ndarray) -> bool:
        """True (and the time set on the stream) when there is a single row to write."""
        if not self.rows or len(frames) != 1:
            return False
        self.rec.set_time(FRAME, sequence=int(np.asarray(frames)[0]))
        kind = "timestamp" if self.epoch else "duration"
        self.rec.set_time(TIME, **{kind: float(np.asarray(seconds)[0])})
        return True

    # ---- what does not change -------------------------------------------------------------

    def log_layout(self, name: str, width: int, height: int) -> None:
        self.rec.send_recording_name(name)
        send_blueprint(self.rec, make_blueprint(width, height))
        for side in CAMERAS:
            self.rec.log(f"camera/{side}", rr.EncodedImage.from_fields(media_type="image/jpeg"),
                         static=True)

    def log_series_style(self, series: str, color: str) -> None:
        """A series' name and colour on its steer and motor plots and its camera paths."""
        rgb = palette.rgb(color)
        for signal in SIGNALS:
            self.rec.log(series_entity(signal, series),
                         rr.SeriesLines(colors=[rgb], names=[series], widths=[1.5]), static=True)
        for side in CAMERAS:
            self.rec.log(path_entity(side, series),
                         rr.LineStrips2D.from_fields(colors=[rgb], radii=PATH_RADIUS), static=True)

    def log_counterfactual_style(self, model: str, modes: Sequence[str]) -> None:
        """Each mode's colour on the model's counterfactual paths in both camera images."""
        for side in CAMERAS:
            for mode in modes:
                rgb = palette.rgb(palette.behavioral_color(mode))
                self.rec.log(counterfactual_entity(side, model, mode),
                             rr.LineStrips2D.from_fields(colors=[rgb]), static=True)

    def log_lanes(self, behavioral_names: Sequence[str], operation_names: Sequence[str], *,
                  recorded: bool = False) -> None:
        """The lanes' states and their palette colours (`recorded`: the as-recorded lane too)."""
        lanes = [("behavioral", behavioral_names, palette.behavioral_color),
                 ("operation", operation_names, palette.operation_color)]
        if recorded:
            lanes.append(("recorded", behavioral_names, palette.behavioral_color))
        for lane, names, color in lanes:
            rgba = np.array([palette.rgba32(color(n)) for n in names], dtype=np.uint32)
            self.rec.log(f"modes/{lane}", rr.StateConfiguration(values=list(names), colors=rgba),
                         static=True)
        rgba = np.array([palette.rgba32(palette.operation_color("correctional"))], np.uint32)
        self.rec.log("modes/correction", rr.StateConfiguration(values=[CORRECTION], colors=rgba),
                     static=True)

    # ---- rows -----------------------------------------------------------------------------

    def log_images(self, side: str, frames: np.ndarray, seconds: np.ndarray,
                   jpegs: Sequence[bytes]) -> None:
        if self._one_row(frames, seconds):
            self.rec.log(f"camera/{side}", rr.EncodedImage(contents=jpegs[0],
                                                           media_type="image/jpeg"))
            return
        sizes = np.fromiter(map(len, jpegs), dtype=np.int32, count=len(jpegs))
        offsets = np.concatenate(([0], np.cumsum(sizes, dtype=np.int64))).astype(np.int32)
        values = pa.array(np.frombuffer(b"".join(jpegs), dtype=np.uint8))
        blobs = pa.ListArray.from_arrays(pa.array(offsets), values, type=BLOB_TYPE)
        self.rec.send_columns(f"camera/{side}", indexes=self._indexes(frames, seconds),
                              columns=rr.EncodedImage.columns(blob=blobs), strict=True)

    def log_scalars(self, signal: str, series: str, frames: np.ndarray, seconds: np.ndarray,
                    values: np.ndarray) -> None:
        if self._one_row(frames, seconds):
            self.rec.log(series_entity(signal, series), rr.Scalars(float(np.asarray(values)[0])))
            return
        self.rec.send_columns(
            series_entity(signal, series), indexes=self._indexes(frames, seconds),
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)), strict=True)

    def log_paths(self, side: str, series: str, frames: np.ndarray, seconds: np.ndarray,
                  uv: np.ndarray, ok: np.ndarray) -> None:
        """Pixel paths (F, P, 2) with visibility (F, P), one per frame (moment)."""
        if self._one_row(frames, seconds):
            visible = np.asarray(uv)[0][np.asarray(ok)[0]].astype(np.float32)  # (K, 2)
            self.rec.log(path_entity(side, series),
                         rr.LineStrips2D([visible] if len(visible) >= 2 else []))
            return
        strips, lengths = strip_column(uv, ok)
        cols = rr.LineStrips2D.columns(strips=strips)
        self.rec.send_columns(path_entity(side, series), indexes=self._indexes(frames, seconds),
                              columns=cols.partition(lengths), strict=True)

    def log_saliency(self, side: str, series: str, frames: np.ndarray, seconds: np.ndarray,
                     heat: np.ndarray) -> None:
        """Saliency maps (F, H, W) uint8 of the `side` image at t, one row per frame; the
        layer lies over the camera frame and under the paths (draw order)."""
        entity = saliency_entity(side, series)
        for f, t, h in zip(np.asarray(frames), np.asarray(seconds), heat, strict=True):
            self.rec.set_time(FRAME, sequence=int(f))
            self.rec.set_time(TIME, duration=float(t))
            self.rec.log(entity, rr.Image(heat_rgba(h), color_model="RGBA", draw_order=5.0))

    def log_counterfactual_paths(self, side: str, model: str, mode: str, frames: np.ndarray,
                                 seconds: np.ndarray, uv: np.ndarray, ok: np.ndarray,
                                 recorded: np.ndarray) -> None:
        """One mode's pixel paths (F, P, 2) with visibility (F, P); `recorded` (F,) bool: the
        frames whose effective mode this is, drawn wide."""
        entity = counterfactual_entity(side, model, mode)
        radii = np.where(np.asarray(recorded, bool), float(RECORDED_RADIUS),
                         float(COUNTERFACTUAL_RADIUS)).astype(np.float32)  # (F,) negative: ui
        if self._one_row(frames, seconds):
            visible = np.asarray(uv)[0][np.asarray(ok)[0]].astype(np.float32)  # (K, 2)
            self.rec.log(entity, rr.LineStrips2D([visible] if len(visible) >= 2 else [],
                                                 radii=[float(radii[0])]))
            return
        strips, lengths = strip_column(uv, ok)
        cols = rr.LineStrips2D.columns(strips=strips, radii=radii[lengths.astype(bool)])
        self.rec.send_columns(entity, indexes=self._indexes(frames, seconds),
                              columns=cols.partition(lengths), strict=True)

    def log_states(self, lane: str, frames: np.ndarray, seconds: np.ndarray,
                   states: Sequence[str]) -> None:
        """Lane `lane` ("behavioral", "operation", "correction", "recorded") changes to these."""
        if self._one_row(frames, seconds):
            self.rec.log(f"modes/{lane}", rr.StateChange(state=list(states)))
            return
        self.rec.send_columns(f"modes/{lane}", indexes=self._indexes(frames, seconds),
                              columns=rr.StateChange.columns(state=list(states)), strict=True)


def clock_is_epoch(timestamps: np.ndarray) -> bool:
    """Whether a run's capture times are seconds since the Unix epoch (shown as dates)."""
    t = np.asarray(timestamps, dtype=np.float64)
    return bool(t.size) and float(t[0]) >= EPOCH_S


def saliency_entity(side: str, series: str) -> str:
    return f"camera/{side}/saliency/{entity_part(series)}"


def heat_rgba(heat: np.ndarray, color: str = palette.SALIENCY) -> np.ndarray:
    """(..., H, W) uint8 heat -> (..., H, W, 4) RGBA: the colour, alpha = heat."""
    out = np.empty((*heat.shape, 4), np.uint8)
    out[..., :3] = palette.rgb(color)
    out[..., 3] = heat
    return out


def model_series_colors(models: Sequence[str],
                        colors: Mapping[str, str] | None = None) -> dict[str, str]:
    """Each model's palette colour: `colors` (the workspace's, by sorted name) or these names'."""
    own = palette.model_colors(models)
    return {m: (colors or {}).get(m, own[m]) for m in models}


__all__ = [
    "APP_ID",
    "CORRECTION",
    "FRAME",
    "GROUND_TRUTH",
    "N_STEPS",
    "TIME",
    "RecordingWriter",
    "clock_is_epoch",
    "counterfactual_entity",
    "entity_part",
    "first_prediction_frames",
    "make_blueprint",
    "model_series_colors",
    "path_entity",
    "heat_rgba",
    "release_closed_recordings",
    "saliency_entity",
    "send_blueprint",
    "series_entity",
    "strip_column",
]
