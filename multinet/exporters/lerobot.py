"""Runs -> one LeRobot dataset (codebase v3.0), one episode per run.

The layout is the one lerobot 0.4's `LeRobotDataset` writes (`multinet.lerobot_format`; the
fixture `tests/fixtures/lerobot_v30_video` was written by it and a test compares the two field by
field): all episodes' rows in `data/chunk-000/file-000.parquet`, each camera's frames in one
`videos/KEY/chunk-000/file-000.mp4` (AV1 through PyAV, as lerobot encodes: yuv420p, a keyframe
every 2 frames; but crf 18, not lerobot's 30, which loses more on 94x168 frames), the episode
table with each episode's rows, video stretch and statistics, the task table and the dataset's
statistics.

The translation, documented in docs/EXPORT.md:
- `observation.state` and `action` are both [steer, motor] in the exports' one convention,
  [-1, 1] (multinet/exporters/common.py), stated in each feature's `info` in meta/info.json
  (`range`, `units`), which `import lerobot` reads back;
- both cameras are video features (a mono run's left frame fills both, as in the run);
- the behavioral mode (label edits applied) is the frame's task;
- `intervention` is true on correctional frames; `operation_mode` keeps the operation mode's
  index, so expert and autonomous frames stay apart;
- timestamps are frame_index / fps (LeRobot's rule): a gap in a run's recording is closed up.

The dataset is written under a temporary name beside `out` and renamed into place when whole.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from multinet import lerobot_format as fmt
from multinet.atomic import fsync_dir
from multinet.exporters.common import (
    CONTROL_RANGE,
    CONTROL_UNITS,
    ExportError,
    ExportRequest,
    to_peer,
)
from multinet.labels import effective_behavioral
from multinet.modes import OperationMode
from multinet.runs import Run, too_short

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
ENCODERS = (("libsvtav1", "av1"), ("libaom-av1", "av1"), ("libx264", "h264"))  # first available
CODECS = ("av1", "h264")  # av1: lerobot's own, smaller; h264: plays in every browser
CRF, GOP = 18, 2  # GOP as lerobot; crf 18: 0.78x the loss of its 30 (benchmarks/lerobot_video_loss)
ROBOT_TYPE = "multinet_car"


@dataclass
class ExportReport:
    path: Path
    episodes: int
    frames: int
    codec: str
    notes: list[str] = field(default_factory=list)


@dataclass
class _Episode:
    """One run's values, gathered while its frames are encoded."""

    name: str
    controls: np.ndarray  # (n, 2) float32 steer, motor
    tasks: list[str]  # per frame
    operation: np.ndarray  # (n,) int64
    image_stats: dict[str, _PixelStats]


class _PixelStats:
    """Per-channel statistics of uint8 frames, exact: a 256-bin histogram per channel."""

    def __init__(self) -> None:
        self.hist = np.zeros((3, 256), np.int64)
        self.frames = 0

    def add(self, img: np.ndarray) -> None:
        for c in range(3):
            self.hist[c] += np.bincount(img[..., c].ravel(), minlength=256)
        self.frames += 1

    def merged(self, other: _PixelStats) -> _PixelStats:
        out = _PixelStats()
        out.hist, out.frames = self.hist + other.hist, self.frames + other.frames
        return out

    def stats(self) -> dict[str, Any]:
        levels = np.arange(256) / 255.0
        n = self.hist.sum(axis=1)
        mean = (self.hist * levels).sum(axis=1) / n
        std = np.sqrt(np.maximum((self.hist * levels**2).sum(axis=1) / n - mean**2, 0.0))
        cum = np.cumsum(self.hist, axis=1)
        nz = self.hist > 0

        def per_channel(v: np.ndarray) -> list:
            return [[[float(x)]] for x in v]

        out = {"min": per_channel(levels[np.argmax(nz, axis=1)]),
               "max": per_channel(levels[255 - np.argmax(nz[:, ::-1], axis=1)]),
               "mean": per_channel(mean), "std": per_channel(std), "count": [self.frames]}
        for key, q in QUANTILES.items():
            out[key] = per_channel(levels[[np.searchsorted(cum[c], q * n[c]) for c in range(3)]])
        return out


def _value_stats(values: Any) -> dict[str, Any]:
    """min and max in the feature's own type (bool, int, float), the rest as floats: as lerobot."""
    raw = np.asarray(values)
    raw = raw.reshape(len(raw), -1)
    v = raw.astype(np.float64)
    out: dict[str, Any] = {
        "min": raw.min(axis=0).tolist(), "max": raw.max(axis=0).tolist(),
        "mean": v.mean(axis=0).tolist(), "std": v.std(axis=0).tolist(), "count": [len(v)],
    }
    if raw.dtype.kind == "f":
        out["min"], out["max"] = v.min(axis=0).tolist(), v.max(axis=0).tolist()
    for key, q in QUANTILES.items():
        out[key] = np.quantile(v, q, axis=0).tolist()
    return out


def _encoder(want: str | None = None) -> tuple[str, str]:
    """(PyAV encoder, codec name): the first available of `want` (None: any, AV1 first)."""
    import av

    if want is not None and want not in CODECS:
        raise ExportError(f"codec {want!r} is not one of {', '.join(CODECS)}")
    for encoder, codec in ENCODERS:
        if (want is None or codec == want) and encoder in av.codecs_available:
            return encoder, codec
    raise ExportError(f"this PyAV has no {want or 'AV1 or H.264'} encoder")


class _Video:
    """One camera's mp4, all episodes one after another; frame k shows at k / fps."""

    def __init__(self, path: Path, encoder: str, fps: int, height: int, width: int,
                 crf: int) -> None:
        import av

        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(path), mode="w", format="mp4",
                                 options={"movflags": "faststart"})
        options = {"g": str(GOP), "crf": str(crf)}
        if encoder == "libsvtav1":
            options["preset"] = "12"
        self.stream = self.container.add_stream(encoder, rate=fps, options=options)
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, "yuv420p"
        self.frames = 0

    def add(self, img: np.ndarray) -> None:
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
        frame.pts = self.frames
        self.frames += 1
        for packet in self.stream.encode(frame):
            self.container.mux(packet)

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()


def _check_runs(runs: Sequence[Path]) -> tuple[int, tuple[int, int], list[str]]:
    """The dataset's fps and frame size; ExportError when the runs disagree."""
    if not runs:
        raise ExportError("no runs to export")
    rates, sizes, notes = {}, {}, []
    for path in runs:
        with Run(path) as run:
            short = too_short(len(run))
            if short:
                raise ExportError(f"{path}: {short}; nothing to export")
            rates[path.name] = run.frame_rate
            sizes[path.name] = run.frame(0).shape[:2]
    fps = {round(r) for r in rates.values()}
    if len(fps) != 1 or min(fps) < 1:
        listed = ", ".join(f"{n} {r:g} fps" for n, r in rates.items())
        raise ExportError(f"a LeRobot dataset has one frame rate; these runs differ ({listed}): "
                          "export them to separate datasets")
    if len(set(sizes.values())) != 1:
        listed = ", ".join(f"{n} {h}x{w}" for n, (h, w) in sizes.items())
        raise ExportError(f"a LeRobot camera has one frame size; these runs differ ({listed})")
    height, width = next(iter(sizes.values()))
    if height % 2 or width % 2:
        raise ExportError(f"{height}x{width} frames: yuv420p video (what LeRobot decodes) needs "
                          "an even width and height")
    rate = next(iter(fps))
    for name, r in rates.items():
        if abs(r - rate) > 0.01 * rate:
            notes.append(f"{name}: {r:g} fps written as {rate} fps (LeRobot's fps is a whole "
                         "number)")
    return rate, (height, width), notes


def _read_episode(path: Path, videos: dict[str, _Video],
                  progress: Callable[[int], None]) -> _Episode:
    with Run(path) as run:
        names = run.behavioral_names
        behavioral = effective_behavioral(run)
        n = len(run)
        stats = {key: _PixelStats() for key in videos}
        for k in range(n):
            for camera, key in fmt.CAMERAS.items():
                img = run.frame(k, camera)  # type: ignore[arg-type]
                videos[key].add(img)
                stats[key].add(img)
            progress(1)
        controls = to_peer(np.stack([run.steer, run.motor], axis=1)).astype(np.float32)
        return _Episode(path.stem, controls, [names[int(b)] for b in behavioral],
                        np.asarray(run.operation, np.int64), stats)


def _features(height: int, width: int, fps: int, codec: str) -> dict[str, Any]:
    controls = {"dtype": "float32", "shape": [2], "names": list(fmt.CONTROL_NAMES),
                "info": {fmt.RANGE_KEY: {n: list(CONTROL_RANGE) for n in fmt.CONTROL_NAMES},
                         fmt.UNITS_KEY: dict(CONTROL_UNITS)}}
    video = {"dtype": "video", "shape": [height, width, 3],
             "names": ["height", "width", "channels"],
             "info": {"video.height": height, "video.width": width, "video.codec": codec,
                      "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                      "video.channels": 3, "has_audio": False}}
    scalar = {"shape": [1], "names": None}
    return {
        fmt.STATE: json.loads(json.dumps(controls)), fmt.ACTION: json.loads(json.dumps(controls)),
        **{key: json.loads(json.dumps(video)) for key in fmt.CAMERAS.values()},
        fmt.INTERVENTION: {"dtype": "bool", **scalar},
        fmt.OPERATION_MODE: {"dtype": "int64", **scalar},
        "timestamp": {"dtype": "float32", **scalar},
        **{c: {"dtype": "int64", **scalar} for c in fmt.INDEX_COLUMNS[1:]},
    }


def _hf_metadata(features: dict[str, Any]) -> bytes:
    """The `huggingface` schema metadata the `datasets` library writes and reads back."""
    out = {}
    for name, f in features.items():
        if f["dtype"] in ("video", "image"):
            continue
        value = {"dtype": f["dtype"], "_type": "Value"}
        out[name] = value if f["shape"] == [1] else {"feature": value, "length": f["shape"][0],
                                                     "_type": "List"}
    return json.dumps({"info": {"features": out}}).encode()


def _write_data(path: Path, episodes: list[_Episode], task_index: dict[str, int],
                features: dict[str, Any], fps: int) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    controls = np.concatenate([e.controls for e in episodes])
    op = np.concatenate([e.operation for e in episodes])
    frame_index = np.concatenate([np.arange(len(e.tasks)) for e in episodes])
    vector = pa.FixedSizeListArray.from_arrays(pa.array(controls.ravel(), pa.float32()), 2)
    columns = {
        fmt.STATE: vector, fmt.ACTION: vector,
        fmt.INTERVENTION: pa.array(op == OperationMode.CORRECTIONAL, pa.bool_()),
        fmt.OPERATION_MODE: pa.array(op, pa.int64()),
        "timestamp": pa.array((frame_index / fps).astype(np.float32), pa.float32()),
        "frame_index": pa.array(frame_index, pa.int64()),
        "episode_index": pa.array(np.concatenate([np.full(len(e.tasks), i) for i, e in
                                                  enumerate(episodes)]), pa.int64()),
        "index": pa.array(np.arange(len(op)), pa.int64()),
        "task_index": pa.array([task_index[t] for e in episodes for t in e.tasks], pa.int64()),
    }
    table = pa.table(columns).replace_schema_metadata({"huggingface": _hf_metadata(features)})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _stats(controls: np.ndarray, op: np.ndarray, frame_index: np.ndarray,
           episode_index: np.ndarray, index: np.ndarray, task_index: np.ndarray,
           pixels: dict[str, _PixelStats], fps: int) -> dict[str, dict[str, Any]]:
    """Every feature's statistics, as lerobot keeps them per episode and for the dataset."""
    return {
        fmt.STATE: _value_stats(controls), fmt.ACTION: _value_stats(controls),
        **{key: s.stats() for key, s in pixels.items()},
        fmt.INTERVENTION: _value_stats(op == OperationMode.CORRECTIONAL),
        fmt.OPERATION_MODE: _value_stats(op),
        "timestamp": _value_stats(frame_index / fps), "frame_index": _value_stats(frame_index),
        "episode_index": _value_stats(episode_index), "index": _value_stats(index),
        "task_index": _value_stats(task_index),
    }


def _episode_stats(e: _Episode, i: int, start: int, fps: int,
                   task_index: dict[str, int]) -> dict[str, dict[str, Any]]:
    n = len(e.tasks)
    return _stats(e.controls, e.operation, np.arange(n), np.full(n, i), start + np.arange(n),
                  np.array([task_index[t] for t in e.tasks]), e.image_stats, fps)


def _dataset_stats(episodes: list[_Episode], fps: int, offsets: list[int],
                   task_index: dict[str, int]) -> dict[str, dict[str, Any]]:
    pixels = {key: _PixelStats() for key in fmt.CAMERAS.values()}
    for e in episodes:
        for key in pixels:
            pixels[key] = pixels[key].merged(e.image_stats[key])
    return _stats(
        np.concatenate([e.controls for e in episodes]),
        np.concatenate([e.operation for e in episodes]),
        np.concatenate([np.arange(len(e.tasks)) for e in episodes]),
        np.concatenate([np.full(len(e.tasks), i) for i, e in enumerate(episodes)]),
        np.arange(offsets[-1]), np.array([task_index[t] for e in episodes for t in e.tasks]),
        pixels, fps)


def _write_episodes(path: Path, episodes: list[_Episode], offsets: list[int], fps: int,
                    task_index: dict[str, int]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = []
    for i, e in enumerate(episodes):
        start, stop = offsets[i], offsets[i + 1]
        row: dict[str, Any] = {
            "episode_index": i, "tasks": list(dict.fromkeys(e.tasks)), "length": stop - start,
            "data/chunk_index": 0, "data/file_index": 0,
            "dataset_from_index": start, "dataset_to_index": stop,
        }
        for key in fmt.CAMERAS.values():
            row.update({f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                        f"videos/{key}/from_timestamp": start / fps,
                        f"videos/{key}/to_timestamp": stop / fps})
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        for feature, stats in _episode_stats(e, i, start, fps, task_index).items():
            row.update({f"stats/{feature}/{k}": v for k, v in stats.items()})
        rows.append(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), path)


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """meta/tasks.parquet as pandas writes it (lerobot reads it with pandas: the task text is
    the frame's index), without needing pandas here."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas = {"index_columns": ["__index_level_0__"],
              "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                  "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
              "columns": [{"name": "task_index", "field_name": "task_index",
                           "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                          {"name": None, "field_name": "__index_level_0__",
                           "pandas_type": "unicode", "numpy_type": "object", "metadata": None}],
              "attributes": {}, "creator": {"library": "pyarrow", "version": pa.__version__}}
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      "__index_level_0__": pa.array(tasks, pa.large_string())})
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas)}), path)


def _write_json(path: Path, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value, indent=4), encoding="utf-8")


def _info(episodes: list[_Episode], frames: int, tasks: int, fps: int,
          features: dict[str, Any]) -> dict[str, Any]:
    return {
        "codebase_version": fmt.WRITTEN_VERSION, "robot_type": ROBOT_TYPE,
        "total_episodes": len(episodes), "total_frames": frames, "total_tasks": tasks,
        "chunks_size": fmt.CHUNKS_SIZE, "data_files_size_in_mb": fmt.DATA_FILES_SIZE_MB,
        "video_files_size_in_mb": fmt.VIDEO_FILES_SIZE_MB, "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"}, "data_path": fmt.DATA_PATH,
        "video_path": fmt.VIDEO_PATH, "features": features,
    }


def _publish(tmp: Path, out: Path) -> None:
    """Every file flushed to disk, then the folder renamed into place (multinet/atomic.py)."""
    for path in sorted(tmp.rglob("*")):
        if path.is_file():
            with open(path, "rb+") as f:
                os.fsync(f.fileno())
    if out.exists():
        if not out.is_dir() or any(out.iterdir()):
            raise ExportError(f"{out} exists and is not an empty folder; a dataset is never "
                              "written over another")
        out.rmdir()
    os.rename(tmp, out)
    fsync_dir(out.parent)


def export_lerobot(runs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], *,
                   progress: Callable[[int, int], None] | None = None,
                   crf: int = CRF, codec: str | None = None) -> ExportReport:
    """Write `runs` as one LeRobot v3.0 dataset at `out` (a new or empty folder).

    `progress(done, total)` counts frames; `crf` is the videos' quality (lower: better, larger;
    benchmarks/lerobot_video_loss.py measures it); `codec` "av1" or "h264" (None: AV1 where this
    PyAV encodes it, else H.264). On any error nothing appears at `out`.
    """
    try:
        import av
        import pyarrow  # noqa: F401 - checked here, before any frame is encoded
    except ImportError as e:
        raise ExportError(f"exporting LeRobot datasets needs {e.name}: pip install "
                          "'multinet-view[import]'") from None
    av.logging.set_level(av.logging.ERROR)
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration otherwise
    paths, out = [Path(r) for r in runs], Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ExportError(f"{out} exists and is not an empty folder; a dataset is never "
                          "written over another")
    fps, (height, width), notes = _check_runs(paths)
    encoder, codec = _encoder(codec)
    total = 0
    for p in paths:
        with Run(p) as run:
            total += len(run)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    done = [0]

    def step(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    try:
        videos = {key: _Video(tmp / fmt.VIDEO_PATH.format(video_key=key, chunk_index=0,
                                                           file_index=0),
                              encoder, fps, height, width, crf) for key in fmt.CAMERAS.values()}
        try:
            episodes = [_read_episode(p, videos, step) for p in paths]
        finally:
            for video in videos.values():
                video.close()
        tasks = list(dict.fromkeys(t for e in episodes for t in e.tasks))
        task_index = {t: i for i, t in enumerate(tasks)}
        offsets = np.concatenate([[0], np.cumsum([len(e.tasks) for e in episodes])]).tolist()
        features = _features(height, width, fps, codec)
        _write_data(tmp / fmt.DATA_PATH.format(chunk_index=0, file_index=0), episodes,
                    task_index, features, fps)
        _write_episodes(tmp / fmt.EPISODES_PATH.format(chunk_index=0, file_index=0), episodes,
                        offsets, fps, task_index)
        _write_tasks(tmp / fmt.TASKS_PARQUET, tasks)
        _write_json(tmp / fmt.STATS, _dataset_stats(episodes, fps, offsets, task_index))
        _write_json(tmp / fmt.INFO, _info(episodes, offsets[-1], len(tasks), fps, features))
        _publish(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ExportReport(out, len(episodes), offsets[-1], codec, notes)


def export(request: ExportRequest) -> Path:
    """`multinet-view export lerobot RUN... --out DIR` (viewer/commands/export.py's table)."""
    return export_lerobot(request.runs, request.out, codec=request.codec,
                          progress=lambda done, total: request.tick(done / max(total, 1))).path


__all__ = ["ExportError", "ExportReport", "export", "export_lerobot"]
