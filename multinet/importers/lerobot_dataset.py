"""Reading a LeRobot dataset (codebase v2.1 or v3.0) as untrusted data: its metadata, an
episode's rows, and its frames (videos through PyAV, PNG bytes through Pillow).

`info.json`'s path templates and the episode tables' file indices are formatted into names that
must stay inside the dataset; parquet files are read by pyarrow and videos by PyAV, and whatever
they raise becomes a SourceError naming the file. The translation into runs is
multinet/importers/lerobot.py; the layout is multinet/lerobot_format.py.
"""

from __future__ import annotations

import dataclasses
import re
import string
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from multinet import lerobot_format as fmt
from multinet.importers.common import SourceError
from multinet.importers.sources import (
    MAX_SOURCE_PIXELS,
    check_member_name,
    expect,
    finite_number,
    inside_source,
    parse_json,
    read_image,
    read_text,
)
from multinet.ingest import FrameStream
from multinet.runs import too_short
from multinet.video_files import Mp4, VideoFileError

MAX_EPISODES = 100_000
# one parquet file's columns, uncompressed: LeRobot writes data files of about 100 MB
MAX_PARQUET_BYTES = 1 << 30
_SPEC = re.compile(r"0?\d{0,2}d?")  # the format specs LeRobot's templates use, e.g. 03d, 06d


def _pyarrow() -> Any:
    try:
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - the import extra installs it
        raise SourceError("reading LeRobot datasets needs pyarrow: pip install "
                          "'multinet-view[import]'") from None
    return pq


@dataclass(frozen=True)
class Feature:
    """One feature of info.json: its dtype, shape and element names (None when unnamed)."""

    name: str
    dtype: str
    shape: tuple[int, ...]
    names: tuple[str, ...] | None
    # element name -> (lo, hi) as the dataset states it (`info.range`, what multinet writes)
    ranges: Mapping[str, tuple[float, float]] = dataclasses.field(default_factory=dict)

    @property
    def is_camera(self) -> bool:
        return self.dtype in ("video", "image")

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1

    def describe(self) -> str:
        names = f" [{', '.join(self.names)}]" if self.names else ""
        return f"{self.dtype} {list(self.shape)}{names}"


@dataclass(frozen=True)
class VideoPart:
    """Where one episode's frames of one camera are: the file and its stretch of time."""

    path: Path
    from_s: float
    to_s: float


@dataclass(frozen=True)
class Episode:
    index: int
    length: int
    data: Path  # the parquet file holding its rows
    videos: Mapping[str, VideoPart]  # camera feature -> its part


@dataclass(frozen=True)
class Dataset:
    """A dataset's metadata read and checked; rows and frames are read per episode later."""

    path: Path
    version: str
    fps: float
    robot_type: str
    features: Mapping[str, Feature]
    tasks: Mapping[int, str]
    episodes: tuple[Episode, ...]

    def cameras(self) -> list[str]:
        return [n for n, f in self.features.items() if f.is_camera]


# --- metadata ------------------------------------------------------------------------------------

def _member(root: Path, name: str, where: str) -> Path:
    """root/name when name is relative and stays inside the dataset, else a SourceError."""
    path = root / check_member_name(name, where)
    inside_source(root, path, where)
    return path


def _template(root: Path, info: Mapping[str, Any], key: str, default: str, where: str,
              **values: Any) -> Path:
    text = info.get(key) or default
    expect(text, str, f"{where}: {key}")
    try:
        for _, field, spec, conversion in string.Formatter().parse(text):
            # only the plain fields LeRobot fills in: no attribute or index lookups, no
            # conversions, no width that would allocate a string of a billion characters
            if field is not None and (field not in values or conversion or
                                      not _SPEC.fullmatch(spec or "")):
                raise ValueError(f"{{{field}{':' + spec if spec else ''}}} is not one of "
                                 f"{', '.join('{' + v + '}' for v in values)}")
        name = text.format(**values)
    except (KeyError, IndexError, ValueError, AttributeError) as e:
        raise SourceError(f"{where}: {key} {text[:80]!r} cannot be filled in ({e})") from None
    return _member(root, name, f"{where}: {key}")


def _json_file(root: Path, rel: str, what: str) -> Any:
    path = root / rel
    inside_source(root, path, str(root))
    return parse_json(read_text(path, what), f"{path}")


def _names(value: Any) -> tuple[str, ...] | None:
    if isinstance(value, dict) and len(value) == 1:  # v2.0 wrote {"motors": [...]}
        value = next(iter(value.values()))
    if isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        return tuple(value)
    return None


def _features(raw: Any, where: str) -> dict[str, Feature]:
    out = {}
    for name, spec in expect(raw, dict, f"{where}: features").items():
        spec = expect(spec, dict, f"{where}: feature {name!r}")
        dtype = expect(spec.get("dtype"), str, f"{where}: feature {name!r} dtype")
        shape = tuple(int(finite_number(s, f"{where}: feature {name!r} shape"))
                      for s in expect(spec.get("shape", [1]), list, f"{where}: {name!r} shape"))
        out[name] = Feature(name, dtype, shape, _names(spec.get("names")),
                            _ranges(spec.get("info"), f"{where}: feature {name!r} info"))
    return out


def _ranges(info: Any, where: str) -> dict[str, tuple[float, float]]:
    """A feature's stated element ranges, `info.range` {name: [lo, hi]}; {} when it has none."""
    if not isinstance(info, dict) or fmt.RANGE_KEY not in info:
        return {}
    out = {}
    for element, pair in expect(info[fmt.RANGE_KEY], dict, f"{where}: range").items():
        pair = expect(pair, list, f"{where}: range {element!r}")
        if len(pair) != 2:
            raise SourceError(f"{where}: range {element!r} must be [lo, hi]")
        lo, hi = (finite_number(v, f"{where}: range {element!r}") for v in pair)
        if lo == hi:
            raise SourceError(f"{where}: range {element!r} has equal ends")
        out[str(element)] = (float(lo), float(hi))
    return out


def read_dataset(path: str | Path) -> Dataset:
    """Read and check a dataset's metadata (info, tasks, episodes); SourceError naming the file."""
    root = Path(path)
    if not root.is_dir():
        raise SourceError(f"{root}: not a folder; a LeRobot dataset is a folder with "
                          "meta/info.json")
    info_path = root / fmt.INFO
    info = expect(_json_file(root, fmt.INFO, "the dataset's info"), dict, str(info_path))
    version = info.get("codebase_version")
    if version not in fmt.SUPPORTED_VERSIONS:
        raise SourceError(f"{info_path}: codebase_version {version!r} is not one this importer "
                          f"reads ({', '.join(fmt.SUPPORTED_VERSIONS)})")
    fps = finite_number(info.get("fps"), f"{info_path}: fps")
    if not 0 < fps <= 1000:
        raise SourceError(f"{info_path}: fps {fps:g} is not a camera's frame rate")
    features = _features(info.get("features"), str(info_path))
    cameras = [n for n, f in features.items() if f.is_camera]
    if not cameras:
        raise SourceError(f"{info_path}: no video or image feature; a run needs a camera")
    if version == "v3.0":
        tasks = _tasks_v3(root)
        episodes = _episodes_v3(root, info, cameras, features)
    else:
        tasks = _tasks_v2(root)
        episodes = _episodes_v2(root, info, cameras, features, fps)
    if not episodes:
        raise SourceError(f"{root}: the dataset lists no episodes")
    robot = info.get("robot_type")
    return Dataset(root, version, fps, robot if isinstance(robot, str) else "", features,
                   tasks, tuple(episodes))


def _jsonl(root: Path, rel: str, what: str) -> Iterator[tuple[int, dict]]:
    path = root / rel
    inside_source(root, path, str(root))
    for n, line in enumerate(read_text(path, what).splitlines(), 1):
        if line.strip():
            yield n, expect(parse_json(line, f"{path}: line {n}"), dict, f"{path}: line {n}")


def _int(value: Any, where: str) -> int:
    number = finite_number(value, where)
    if number != int(number) or number < 0:
        raise SourceError(f"{where} is {value!r}, expected a whole number >= 0")
    return int(number)


def _tasks_v2(root: Path) -> dict[int, str]:
    out = {}
    for n, row in _jsonl(root, fmt.TASKS_JSONL, "the task list"):
        where = f"{root / fmt.TASKS_JSONL}: line {n}"
        out[_int(row.get("task_index"), f"{where}: task_index")] = \
            expect(row.get("task"), str, f"{where}: task")
    return out


def _episodes_v2(root: Path, info: Mapping[str, Any], cameras: list[str],
                 features: Mapping[str, Feature], fps: float) -> list[Episode]:
    chunks = _int(info.get("chunks_size", fmt.CHUNKS_SIZE), f"{root / fmt.INFO}: chunks_size") or 1
    where = str(root / fmt.INFO)
    out = []
    for n, row in _jsonl(root, fmt.EPISODES_JSONL, "the episode list"):
        at = f"{root / fmt.EPISODES_JSONL}: line {n}"
        index = _int(row.get("episode_index"), f"{at}: episode_index")
        length = _int(row.get("length"), f"{at}: length")
        chunk = index // chunks
        data = _template(root, info, "data_path", fmt.DATA_PATH_V21, where,
                         episode_chunk=chunk, episode_index=index)
        videos = {key: VideoPart(_template(root, info, "video_path", fmt.VIDEO_PATH_V21, where,
                                           episode_chunk=chunk, video_key=key,
                                           episode_index=index), 0.0, length / fps)
                  for key in cameras if features[key].dtype == "video"}
        out.append(Episode(index, length, data, videos))
        if len(out) > MAX_EPISODES:
            raise SourceError(f"{at}: more than {MAX_EPISODES} episodes")
    return out


def _parquet(path: Path, columns: list[str] | None = None) -> Any:
    """A parquet file as a pyarrow Table; SourceError naming the file when it is not one."""
    pq = _pyarrow()
    import pyarrow as pa

    if not path.is_file():
        raise SourceError(f"{path}: missing")
    try:
        if columns is not None:
            present = set(pq.read_schema(path).names)
            missing = [c for c in columns if c not in present]
            if missing:
                raise SourceError(f"{path}: no column {missing[0]!r} (it has "
                                  f"{', '.join(sorted(present))[:300]})")
        _check_parquet_size(pq, path, columns)
        return pq.read_table(path, columns=columns)
    except SourceError:
        raise
    except (pa.ArrowException, OSError, ValueError) as e:
        raise SourceError(f"{path}: not a readable parquet file "
                          f"({type(e).__name__}: {str(e)[:200]})") from None


def _check_parquet_size(pq: Any, path: Path, columns: list[str] | None) -> None:
    """SourceError when the columns read declare more than MAX_PARQUET_BYTES uncompressed.

    pyarrow decompresses what is read whole (snappy, zstd): a small file of 2 GiB of zeros
    would take that much memory. Its footer declares each column chunk's uncompressed size,
    checked here before any page is read. (A page header that lies beyond its column chunk's
    total is pyarrow's to catch.)
    """
    meta = pq.read_metadata(path)
    wanted = None if columns is None else tuple(columns)
    total = 0
    for g in range(meta.num_row_groups):
        group = meta.row_group(g)
        for c in range(group.num_columns):
            chunk = group.column(c)
            name = chunk.path_in_schema
            if wanted is None or any(name == w or name.startswith(w + ".") for w in wanted):
                total += chunk.total_uncompressed_size
    if total > MAX_PARQUET_BYTES:
        raise SourceError(f"{path}: its columns declare {total:,} bytes uncompressed, more than "
                          f"the {MAX_PARQUET_BYTES >> 20} MiB a data file is read with; it is "
                          "not decompressed")


def _tasks_v3(root: Path) -> dict[int, str]:
    path = root / fmt.TASKS_PARQUET
    inside_source(root, path, str(root))
    table = _parquet(path)
    if "task_index" not in table.column_names:
        raise SourceError(f"{path}: no task_index column")
    text = [c for c in table.column_names if c != "task_index"]
    if not text:
        raise SourceError(f"{path}: no column holds the task text")
    out = {}
    for k, (i, task) in enumerate(zip(table["task_index"].to_pylist(),
                                      table[text[0]].to_pylist(), strict=True)):
        out[_int(i, f"{path}: row {k}: task_index")] = expect(task, str, f"{path}: row {k}: task")
    return out


def _episodes_v3(root: Path, info: Mapping[str, Any], cameras: list[str],
                 features: Mapping[str, Feature]) -> list[Episode]:
    files = sorted((root / "meta").glob("episodes/chunk-*/file-*.parquet"))
    if not files:
        raise SourceError(f"{root}: no meta/episodes/chunk-*/file-*.parquet (a v3.0 dataset "
                          "lists its episodes there)")
    where = str(root / fmt.INFO)
    videos = [k for k in cameras if features[k].dtype == "video"]
    columns = ["episode_index", "length", "data/chunk_index", "data/file_index",
               "dataset_from_index", "dataset_to_index"]
    for key in videos:
        columns += [f"videos/{key}/{c}" for c in ("chunk_index", "file_index", "from_timestamp",
                                                   "to_timestamp")]
    out = []
    for file in files:
        inside_source(root, file, str(root))
        rows = _parquet(file, columns).to_pylist()
        for k, row in enumerate(rows):
            at = f"{file}: row {k}"
            ints = {c: _int(row[c], f"{at}: {c}") for c in columns[:6]}
            index = ints["episode_index"]
            if ints["dataset_to_index"] - ints["dataset_from_index"] != ints["length"]:
                raise SourceError(f"{at}: episode {index}: dataset_from_index.."
                                  f"dataset_to_index is not its length {ints['length']}")
            data = _template(root, info, "data_path", fmt.DATA_PATH, where,
                             chunk_index=ints["data/chunk_index"],
                             file_index=ints["data/file_index"])
            parts = {}
            for key in videos:
                c = f"videos/{key}/"
                parts[key] = VideoPart(
                    _template(root, info, "video_path", fmt.VIDEO_PATH, where, video_key=key,
                              chunk_index=_int(row[c + "chunk_index"], f"{at}: {c}chunk_index"),
                              file_index=_int(row[c + "file_index"], f"{at}: {c}file_index")),
                    finite_number(row[c + "from_timestamp"], f"{at}: {c}from_timestamp"),
                    finite_number(row[c + "to_timestamp"], f"{at}: {c}to_timestamp"))
            out.append(Episode(index, ints["length"], data, parts))
            if len(out) > MAX_EPISODES:
                raise SourceError(f"{file}: more than {MAX_EPISODES} episodes")
    return sorted(out, key=lambda e: e.index)


# --- rows and frames -----------------------------------------------------------------------------

def column(table: Any, name: str, size: int, where: str) -> np.ndarray:
    """A feature's column as (rows, size) float64: scalars and fixed-length lists alike."""
    import pyarrow as pa
    import pyarrow.compute as pc

    col = table[name].combine_chunks()
    if pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type) or \
            pa.types.is_large_list(col.type):
        lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
        if (lengths != size).any():
            bad = int(lengths[lengths != size][0])
            raise SourceError(f"{where}: column {name} has a row of {bad} values, info.json "
                              f"says {size}")
        flat = pc.list_flatten(col).to_numpy(zero_copy_only=False)
        values = np.asarray(flat, np.float64).reshape(-1, size)
    else:
        values = np.asarray(col.to_numpy(zero_copy_only=False), np.float64).reshape(-1, 1)
    return values


def episode_rows(ds: Dataset, ep: Episode, columns: list[str],
                 files: dict[Path, Any] | None = None) -> Any:
    """The episode's rows of its data file, in frame order, checked against its length.

    `files` keeps the data files already read (v3.0 packs many episodes into one), so each is
    read once per import rather than once per episode.
    """
    import pyarrow.compute as pc

    files = {} if files is None else files
    if ep.data not in files:
        inside_source(ds.path, ep.data, str(ds.path))
        files[ep.data] = _parquet(ep.data, list(dict.fromkeys([*fmt.INDEX_COLUMNS, *columns])))
    table = files[ep.data]
    table = table.filter(pc.equal(table["episode_index"], ep.index))
    if table.num_rows != ep.length:
        raise SourceError(f"{ep.data}: {table.num_rows} rows of episode {ep.index}, but the "
                          f"episode list says {ep.length}")
    short = too_short(table.num_rows)
    if short:
        raise SourceError(f"{ep.data}: episode {ep.index} has {short}")
    return table.sort_by("frame_index")


class VideoFrames:
    """Frames of one episode in one video file, decoded forward as `ingest` asks for them.

    Frame i is the one shown at `from_s + times[i]`; a request for an earlier frame than the
    last one reopens the file. Each frame is checked against MAX_SOURCE_PIXELS before decoding.
    """

    def __init__(self, part: VideoPart, times: np.ndarray, fps: float, where: str) -> None:
        self.part, self.times, self.where = part, part.from_s + times, where
        self.tol = 0.5 / fps
        self._mp4: Mp4 | None = None
        self._container: Any = None
        self._frames: Iterator[Any] | None = None
        self._last: tuple[float, np.ndarray] | None = None
        self._next = 0

    def _open(self) -> None:
        import av

        self.close()
        try:  # MP4 only, from this file only: a playlist or concat list would read others
            self._mp4 = Mp4(self.part.path)
            self._container = self._mp4.container
            stream = self._container.streams.video[0]
        except VideoFileError as e:
            raise SourceError(str(e)) from None
        except (av.error.FFmpegError, IndexError, OSError) as e:
            raise SourceError(f"{self.part.path}: not a readable video ({e})") from None
        if stream.width * stream.height > MAX_SOURCE_PIXELS:
            raise SourceError(f"{self.part.path}: {stream.width}x{stream.height} frames are "
                              f"larger than a camera frame can be")
        stream.thread_type = "AUTO"
        if self.part.from_s > 0 and stream.time_base is not None:
            self._container.seek(int(self.part.from_s / stream.time_base), stream=stream,
                                 backward=True, any_frame=False)
        self._frames = self._container.decode(stream)
        self._last, self._next = None, 0

    def _decoded(self) -> tuple[float, Any]:
        import av

        try:
            frame = next(self._frames)  # type: ignore[arg-type]
        except StopIteration:
            raise EOFError from None
        except (av.error.FFmpegError, OSError) as e:
            raise SourceError(f"{self.part.path}: cannot be decoded ({e})") from None
        return float(frame.time if frame.time is not None else -1.0), frame

    def get(self, i: int) -> np.ndarray:
        if self._frames is None or i < self._next:
            self._open()
        want = float(self.times[i])
        while self._last is None or self._last[0] < want - self.tol:
            try:
                t, frame = self._decoded()
            except EOFError:
                raise SourceError(f"{self.where}: frame {i} (at {want:.3f} s) is not in "
                                  f"{self.part.path.name}, which ends before it") from None
            if t >= want - self.tol:
                self._last = (t, frame.to_ndarray(format="rgb24"))
        if abs(self._last[0] - want) > self.tol:
            raise SourceError(f"{self.where}: no frame of {self.part.path.name} at {want:.3f} s "
                              f"(the nearest is at {self._last[0]:.3f} s)")
        self._next = i + 1
        return self._last[1]

    def close(self) -> None:
        if self._mp4 is not None:
            self._mp4.close()
        self._mp4 = self._container = None


def _image_frames(ds: Dataset, table: Any, key: str,
                  where: str) -> Callable[[int], np.ndarray]:
    col = table[key].combine_chunks()

    def get(i: int) -> np.ndarray:
        cell = col[i].as_py()
        at = f"{where}: frame {i} of {key}"
        if isinstance(cell, dict) and cell.get("bytes"):
            return read_image(cell["bytes"], at)
        if isinstance(cell, dict) and isinstance(cell.get("path"), str):
            return read_image(_member(ds.path, cell["path"], at), at)
        raise SourceError(f"{at}: neither PNG bytes nor a file name")

    return get


def frames(ds: Dataset, ep: Episode, table: Any, key: str, times: np.ndarray,
           where: str) -> tuple[FrameStream, VideoFrames | None]:
    """A camera's frames of an episode; the VideoFrames to close after, for a video feature."""
    if ds.features[key].dtype == "image":
        return FrameStream(times, _image_frames(ds, table, key, where)), None
    part = ep.videos[key]
    inside_source(ds.path, part.path, where)
    if not part.path.is_file():
        raise SourceError(f"{part.path}: missing (the video of {key}, episode {ep.index})")
    video = VideoFrames(part, times, ds.fps, f"{where}: {key}")
    return FrameStream(times, video.get), video


__all__ = [
    "Dataset", "Episode", "Feature", "VideoFrames", "VideoPart", "column", "episode_rows",
    "frames", "read_dataset",
]
