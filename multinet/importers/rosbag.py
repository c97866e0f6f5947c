"""ROS1 bags, ROS2 bags (sqlite3 or mcap storage) and bare `.mcap` files -> runs.

Bags and ros2-profile `.mcap` files are read through the pure-Python `rosbags`; ros1-profile
`.mcap` files through the `mcap` library's reader and rosbags' ROS1 typestore
(`multinet.importers.mcap_ros1`), so every message is decoded by the same code.

A topic map says which topic is the left image, the right image, steer, motor, the behavioral
and the operation mode; topics not named are found by their names and types (see `_AUTO`).
Images are sensor_msgs Image (rgb8, bgr8, rgba8, bgra8, mono8) or CompressedImage (JPEG, PNG),
or foxglove_msgs CompressedImage; signals are std_msgs Float32, Float64, Int32 or String
(numeric text), or the `steer`/`motor` fields of `multinet_msgs/msg/Controls` (what
`export mcap` writes), mapped linearly onto [0, 1]; modes are Int32 indices or String names.
Each stream keeps its own timestamps, the header stamp (capture time) when the messages carry
one, else the bag's receive time, and `multinet.ingest` brings them onto the left camera's
frames.

`rosbags` is the optional extra `import`; without it, a SourceError says how to install it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from multinet.importers.bag_chunks import check_bag_chunks
from multinet.importers.common import (
    ChosenRange,
    LinearMap,
    ModeNames,
    SourceError,
    refuse_outside,
    run_name,
    run_path,
)
from multinet.importers.plan import PlannedRun, Progress
from multinet.importers.sources import inside_source, read_image
from multinet.ingest import FrameStream, IngestReport, ModeStream, SignalStream, ingest
from multinet.runs import Encoding

IMAGE = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage",
         "foxglove_msgs/msg/CompressedImage")
# steer and motor in one message (float fields named steer and motor): what `export mcap` writes
CONTROLS = "multinet_msgs/msg/Controls"
SIGNAL = ("std_msgs/msg/Float32", "std_msgs/msg/Float64", "std_msgs/msg/Int32",
          "std_msgs/msg/String", CONTROLS)
MODE = ("std_msgs/msg/Int32", "std_msgs/msg/String")
ROLES: dict[str, tuple[str, ...]] = {"left": IMAGE, "right": IMAGE, "steer": SIGNAL,
                                     "motor": SIGNAL, "behavioral": MODE, "operation": MODE}
# Topic names that a role is found by when the map does not name it.
_AUTO = {"steer": r"steer|angle", "motor": r"motor|throttle", "behavioral": r"behavio",
         "operation": r"operation|drive_?mode|pilot_?mode|user_?mode|autonomy"}
# A mode topic with a generic name (`/mode`, `mode`, `/car/state`, `*/mode_status`): its role
# comes from what its String messages hold (behavioral or operation names); an Int32 one named
# like this is the operation mode (who drives is what cars publish as a bare `mode`).
_GENERIC_MODE = r"(^|/)(mode|modes|state|status|mode_status)$|(^|/)mode[^/]*$"
MODE_SAMPLES = 50  # String messages read per candidate topic to tell its role by content
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
TimeSource = Literal["header", "bag"]


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class TopicMap:
    """Which topic plays which role; None means: find it by name and type."""

    left: str | None = None
    right: str | None = None
    steer: str | None = None
    motor: str | None = None
    behavioral: str | None = None
    operation: str | None = None
    mono: bool = False  # ignore any right camera: the left image fills both sides


@dataclass(frozen=True)
class RosbagOptions:
    """How a bag's values become a run's; the CLI flags of `import rosbag` map to these."""

    steer_range: LinearMap | None = None  # raw LO -> 0, HI -> 1; None: -1,1 assumed (checked)
    motor_range: LinearMap | None = None
    time_source: TimeSource = "header"  # header stamps where messages carry them, else bag
    behavioral_map: Mapping[str, str] = field(default_factory=dict)  # recorded value -> mode
    operation_map: Mapping[str, str] = field(default_factory=dict)
    default_behavioral: int = 0
    default_operation: int = 0
    gap_factor: float = 2.0
    size: tuple[int, int] = (94, 168)
    encoding: Encoding = "jpeg"

    def __post_init__(self) -> None:
        ModeNames.behavioral(self.behavioral_map)  # raise ValueError naming a bad map item
        ModeNames.operation(self.operation_map)
        if self.time_source not in ("header", "bag"):
            raise ValueError(f"time_source must be 'header' or 'bag', not {self.time_source!r}")
        if not self.gap_factor > 1:
            raise ValueError(f"gap_factor must be > 1 frame period, not {self.gap_factor}")


def _anyreader(path: Path) -> Any:
    """An unopened reader for one bag: rosbags' AnyReader, or ours for a ros1-profile .mcap.

    ROS2 bags before Iron do not carry their message definitions, so the standard ones
    (std_msgs, sensor_msgs: unchanged across distributions) come from rosbags' Humble store.
    """
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise SourceError("reading ROS bags needs the rosbags library: "
                          "pip install 'multinet-view[import]'") from None
    if path.is_file() and path.suffix == ".mcap":
        from multinet.importers.mcap_ros1 import McapRos1Reader, mcap_profile

        profile = mcap_profile(path)
        if profile == "ros1":
            return McapRos1Reader(path)
        if profile != "ros2":
            raise SourceError(f"{path}: MCAP profile {profile!r} is not ros1 or ros2; only ROS "
                              "messages can be imported")
    return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def bag_path(path: str | Path) -> Path:
    """The path a reader opens: a ROS1 .bag, a ROS2 bag folder (also from its .db3/.mcap), or a
    bare .mcap file (no metadata.yaml beside it: what Foxglove and the MCAP CLI write)."""
    p = Path(path)
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
        return p.parent
    if not p.exists():
        raise SourceError(f"{p}: no such bag")
    if p.is_file() and p.suffix not in (".bag", ".mcap"):
        raise SourceError(f"{p}: a ROS1 bag ends in .bag, an MCAP file in .mcap, a ROS2 bag is "
                          "a folder")
    if p.is_dir():  # metadata.yaml and the storage files it names: none may lead out
        for entry in p.iterdir():
            inside_source(p, entry, str(p))
    check_bag_chunks(p)  # before any reader decompresses a chunk whole
    return p


class _Bag:
    """An open bag; rosbags' errors become SourceErrors that name the bag."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.reader = _anyreader(path)
            self.reader.open()
        except SourceError:
            raise
        except Exception as e:  # rosbags raises several types for unreadable bags
            raise SourceError(f"{path}: not a readable ROS bag ({e})") from None

    def topics(self) -> list[TopicInfo]:
        return sorted((TopicInfo(n, t.msgtype or "?", t.msgcount)
                       for n, t in self.reader.topics.items()), key=lambda t: t.name)

    def messages(self, topics: set[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic, bag time ns, message) in bag order; a message that fails names its topic."""
        conns = [c for c in self.reader.connections if c.topic in topics]
        for conn, t_ns, raw in self._raw(conns):
            try:
                msg = self.reader.deserialize(raw, conn.msgtype)
            except Exception as e:
                raise SourceError(f"{self.path}: topic {conn.topic}: a message at bag time "
                                  f"{t_ns / 1e9:.3f} s cannot be decoded ({e})") from None
            yield conn.topic, t_ns, msg

    def _raw(self, conns: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
        """The reader's raw messages; a damaged chunk (checksum, compression, a record that
        names no channel) is a SourceError naming the bag, not the reader's own exception."""
        it = iter(self.reader.messages(connections=conns))
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except Exception as e:  # rosbags and mcap raise many types for damaged data
                raise SourceError(f"{self.path}: the recording is damaged ({type(e).__name__}: "
                                  f"{e})") from None
            yield item

    def close(self) -> None:
        self.reader.close()


def list_topics(bag: str | Path) -> list[TopicInfo]:
    """The bag's topics with their message types and counts, sorted by name."""
    b = _Bag(bag_path(bag))
    try:
        return b.topics()
    finally:
        b.close()


def resolve_topics(topics: list[TopicInfo], given: TopicMap, where: str = "bag", *,
                   samples: Mapping[str, list[Any]] | None = None,
                   modes: tuple[ModeNames, ModeNames] | None = None,
                   why: dict[str, str] | None = None) -> dict:
    """role -> topic name (or None for an absent optional role), checked against the bag.

    A mode role not named and not found by its name (`_AUTO`) is looked for among the topics
    with a generic mode name and the String topics, by the values in `samples` (topic -> its
    first messages' values, `mode_samples`), read as names by `modes` (behavioral, operation;
    the maps given). `why`, when given, gets role -> how a role found automatically was found.
    """
    by_name = {t.name: t for t in topics}
    roles: dict[str, str | None] = {}
    for role, types in ROLES.items():
        name = getattr(given, role)
        if name is None:
            continue
        if name not in by_name:
            raise SourceError(f"{where}: topic {name!r} (--{role}) is not in the bag; its "
                              f"topics are {', '.join(by_name) or 'none'}")
        if by_name[name].msgtype not in types:
            raise SourceError(f"{where}: topic {name!r} (--{role}) is {by_name[name].msgtype}; "
                              f"{role} needs {' or '.join(types)}")
        roles[role] = name
    taken = set(roles.values())
    free = [t for t in topics if t.name not in taken and t.count > 0]
    if "left" not in roles:
        roles.update(_auto_images(free, where, right_given="right" in roles))
    elif "right" not in roles:
        roles["right"] = _one_of([t for t in free if "right" in t.name.lower()
                                       and t.msgtype in IMAGE], "right", where)
    if given.mono:
        roles["right"] = None
    controls = [t for t in free if t.msgtype == CONTROLS and t.name not in roles.values()]
    if len(controls) == 1:  # one message holds both; a role named on the command line stays
        for role in ("steer", "motor"):
            roles.setdefault(role, controls[0].name)
    for role, pattern in _AUTO.items():
        if role not in roles:
            found = [t for t in free if t.msgtype in ROLES[role] and t.name not in roles.values()
                     and re.search(pattern, t.name, re.IGNORECASE)]
            roles[role] = _one_of(found, role, where) if len(found) != 1 else found[0].name
            if roles[role] is not None and why is not None:
                why[role] = f"by name ({pattern})"
    for role, (topic, reason) in _modes_by_content(free, roles, samples or {}, modes).items():
        roles[role] = topic
        if why is not None:
            why[role] = reason
    for role in ("left", "steer", "motor"):
        if roles.get(role) is None:
            raise SourceError(
                f"{where}: no {role} topic found (looked for "
                f"{_AUTO.get(role, 'image topics')} of type {' or '.join(ROLES[role])}); "
                f"name it with --{role} TOPIC (--list shows the topics)")
    return roles


def _content_role(values: list[Any], modes: tuple[ModeNames, ModeNames]) -> str | None:
    """'behavioral' or 'operation' when every text value is a name (or alias) of one kind only."""
    texts = [v for v in values if isinstance(v, str)]
    if not texts or len(texts) != len(values):
        return None
    fits = [all(names.index(v) is not None for v in texts) for names in modes]
    if fits == [True, False]:
        return "behavioral"
    if fits == [False, True]:
        return "operation"
    return None


def _modes_by_content(free: list[TopicInfo], roles: dict, samples: Mapping[str, list[Any]],
                      modes: tuple[ModeNames, ModeNames] | None) -> dict[str, tuple[str, str]]:
    """Mode roles still open -> (topic, why): a String topic whose sampled values are all mode
    names of one kind, or an Int32 topic with a generic mode name (the operation mode)."""
    modes = modes or (ModeNames.behavioral(), ModeNames.operation())
    found: dict[str, list[tuple[str, str]]] = {"behavioral": [], "operation": []}
    taken = {t for t in roles.values() if t}
    for t in free:
        if t.name in taken or t.msgtype not in MODE:
            continue
        generic = re.search(_GENERIC_MODE, t.name, re.IGNORECASE) is not None
        if t.msgtype == "std_msgs/msg/String" and t.name in samples:
            role = _content_role(samples[t.name], modes)
            if role is not None:
                shown = ", ".join(sorted({str(v) for v in samples[t.name]})[:4])
                found[role].append((t.name, f"by content ({shown})"))
        elif t.msgtype == "std_msgs/msg/Int32" and generic:
            found["operation"].append((t.name, "by name: an Int32 mode topic is the operation"))
    out: dict[str, tuple[str, str]] = {}
    for role, hits in found.items():
        if roles.get(role) is None and len(hits) == 1:
            out[role] = hits[0]
    return out


def mode_samples(bag: _Bag, topics: list[TopicInfo],
                 limit: int = MODE_SAMPLES) -> dict[str, list[Any]]:
    """The first `limit` values of each String topic: what tells a mode topic by its content."""
    wanted = {t.name for t in topics if t.msgtype == "std_msgs/msg/String" and t.count > 0}
    out: dict[str, list[Any]] = {name: [] for name in wanted}
    open_ = set(wanted)
    if not open_:
        return out
    for topic, _, msg in bag.messages(wanted):
        if topic in open_:
            out[topic].append(str(msg.data).strip())
            if len(out[topic]) >= limit:
                open_.discard(topic)
                if not open_:
                    break
    return out


def suggest_topics(bag: str | Path, given: TopicMap | None = None,
                   options: RosbagOptions | None = None) -> tuple[list[TopicInfo], dict, dict]:
    """(topics, role -> topic, role -> how it was found): what `--list` shows and import uses.

    Raises SourceError when a required role cannot be found (the message says which).
    """
    opts = options or RosbagOptions()
    path = bag_path(bag)
    b = _Bag(path)
    try:
        topics = b.topics()
        samples = mode_samples(b, topics)
    finally:
        b.close()
    why: dict[str, str] = {}
    roles = resolve_topics(topics, given or TopicMap(), str(path), samples=samples,
                           modes=_mode_names(opts), why=why)
    return topics, roles, why


def _mode_names(opts: RosbagOptions) -> tuple[ModeNames, ModeNames]:
    return ModeNames.behavioral(opts.behavioral_map), ModeNames.operation(opts.operation_map)


def _one_of(found: list[TopicInfo], role: str, where: str) -> str | None:
    """One topic from candidates for a role; raw and compressed copies of one camera count once
    (the raw one is taken: it is lossless). Several cameras are an error naming them."""
    if not found:
        return None
    bases = {re.sub(r"/compressed$", "", t.name) for t in found}
    if len(bases) > 1:
        raise SourceError(f"{where}: several topics could be {role}: "
                          f"{', '.join(t.name for t in found)}; choose one with --{role} TOPIC")
    raw = [t for t in found if t.msgtype == IMAGE[0] or not t.name.endswith("/compressed")]
    return (raw or found)[0].name


def _auto_images(free: list[TopicInfo], where: str, right_given: bool) -> dict[str, str | None]:
    images = [t for t in free if t.msgtype in IMAGE and "depth" not in t.name.lower()]
    left = [t for t in images if "left" in t.name.lower()]
    right = [t for t in images if "right" in t.name.lower()]
    if left:
        out = {"left": _one_of(left, "left", where)}
        if not right_given:
            out["right"] = _one_of(right, "right", where)
        return out
    if not right and images:  # one camera, not named left or right: mono
        return {"left": _one_of(images, "left", where), "right": None}
    return {"left": None}


def decode_image(msg: Any, where: str) -> np.ndarray:
    """A sensor_msgs Image or CompressedImage as HxWx3 uint8 RGB."""
    if hasattr(msg, "format"):  # CompressedImage
        if "depth" in msg.format.lower():
            raise SourceError(f"{where}: compressed depth ({msg.format!r}) is not a camera image")
        return read_image(msg.data.tobytes(), f"{where}: {msg.format!r} data")
    enc = msg.encoding.lower()
    if enc not in _CHANNELS:
        raise SourceError(f"{where}: image encoding {msg.encoding!r} is not supported "
                          f"(supported: {', '.join(_CHANNELS)})")
    c, h, w, step = _CHANNELS[enc], int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if step < w * c or data.size < h * step:
        raise SourceError(f"{where}: {data.size} bytes cannot hold a {w}x{h} {enc} image "
                          f"with row step {step}")
    px = data[: h * step].reshape(h, step)[:, : w * c].reshape(h, w, c)
    if enc == "mono8":
        return np.repeat(px, 3, axis=2)
    return np.ascontiguousarray(px[..., 2::-1] if enc.startswith("bgr") else px[..., :3])


def _stamp(msg: Any) -> int | None:
    """The capture time: a ROS header's stamp, or Foxglove's `timestamp` field."""
    header = getattr(msg, "header", None)
    stamp = header.stamp if header is not None else getattr(msg, "timestamp", None)
    if stamp is None:
        return None
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


@dataclass
class _Stream:
    topic: str
    bag_ns: list[int] = field(default_factory=list)
    header_ns: list[int | None] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)

    def times(self, source: TimeSource, notes: list[str]) -> np.ndarray:
        """Seconds: header stamps when wanted and all set, else bag times (noted).

        A zero stamp is an unset header, except on the first message: a recording whose clock
        starts at 0 (a simulated drive exported to MCAP) has its frame 0 at t = 0.
        """
        stamps = self.header_ns
        none_set = all(not s for s in stamps)  # headers never filled in: no note either
        unset = [none_set or s is None or (s == 0 and k > 0) for k, s in enumerate(stamps)]
        if source == "header" and stamps and not any(unset):
            return np.asarray(stamps, np.int64) / 1e9
        if source == "header" and not all(unset):
            notes.append(f"{self.topic}: some header stamps are zero; bag times used")
        return np.asarray(self.bag_ns, np.int64) / 1e9


def _value(role: str, topic: str, k: int, msg: Any, modes: dict[str, ModeNames]) -> Any:
    if role in ("left", "right"):
        return None  # frames are read again, lazily, when the run is written
    data = getattr(msg, role) if not hasattr(msg, "data") and hasattr(msg, role) else msg.data
    if role in modes:
        index = modes[role].index(data)
        if index is None:
            raise modes[role].unknown(data, f"topic {topic} message {k}", f"--{role}-map")
        return index
    try:
        return float(data)
    except ValueError:
        raise SourceError(f"topic {topic} message {k}: {data!r} is not a number "
                          f"({role} needs numbers)") from None


def _read_streams(bag: _Bag, roles: dict, opts: RosbagOptions) -> dict[str, _Stream]:
    """One pass over the bag: every selected topic's times, and values for signals and modes."""
    modes = {"behavioral": ModeNames.behavioral(opts.behavioral_map),
             "operation": ModeNames.operation(opts.operation_map)}
    streams = {role: _Stream(topic) for role, topic in roles.items() if topic}
    by_topic: dict[str, list[str]] = {}
    for role, topic in roles.items():
        if topic:
            by_topic.setdefault(topic, []).append(role)
    for topic, t_ns, msg in bag.messages(set(by_topic)):
        for role in by_topic[topic]:
            s = streams[role]
            s.values.append(_value(role, topic, len(s.bag_ns), msg, modes))
            s.bag_ns.append(t_ns)
            s.header_ns.append(_stamp(msg))
    for role, s in streams.items():
        if not s.bag_ns:
            raise SourceError(f"{bag.path}: topic {s.topic} ({role}) has no messages")
    return streams


class _FrameCursor:
    """Frames of one image topic by index, read forward through its own reader.

    `ingest` asks for frames in time order, so a forward cursor reads the bag once; a request
    for an earlier frame reopens the topic.
    """

    def __init__(self, path: Path, topic: str) -> None:
        self.path, self.topic = path, topic
        self._bag: _Bag | None = None
        self._it: Iterator[tuple[str, int, Any]] | None = None
        self._pos = -1
        self._last: tuple[int, np.ndarray] | None = None

    def get(self, i: int) -> np.ndarray:
        if self._last is not None and self._last[0] == i:
            return self._last[1]
        if self._it is None or i <= self._pos:
            self.close()
            self._bag = _Bag(self.path)
            self._it, self._pos = self._bag.messages({self.topic}), -1
        msg = None
        while self._pos < i:
            _, _, msg = next(self._it)
            self._pos += 1
        img = decode_image(msg, f"{self.path}: topic {self.topic} message {i}")
        self._last = (i, img)
        return img

    def close(self) -> None:
        if self._bag is not None:
            self._bag.close()
        self._bag, self._it, self._last = None, None, None


def chosen_range(given: LinearMap | None, role: str) -> ChosenRange:
    """The flag's range, else DonkeyCar's and ROS's -1,1, assumed (so checked against the data)."""
    if given is not None:
        return ChosenRange(given, f"--{role}-range", assumed=False)
    return ChosenRange(LinearMap(), "assumed: DonkeyCar's and ROS's units", assumed=True)


def signal_spans(bag: str | Path, roles: dict, options: RosbagOptions | None = None
                 ) -> dict[str, tuple[ChosenRange, float, float]]:
    """steer and motor -> (the range they are read with, observed min, max): for `--list`."""
    opts = options or RosbagOptions()
    b = _Bag(bag_path(bag))
    try:
        streams = _read_streams(b, {r: roles[r] for r in ("steer", "motor")}, opts)
    finally:
        b.close()
    out = {}
    for role, s in streams.items():
        v = np.asarray(s.values, np.float64)
        out[role] = (chosen_range(getattr(opts, f"{role}_range"), role), float(v.min()),
                     float(v.max()))
    return out


def _signal(s: _Stream, chosen: ChosenRange, role: str, opts: RosbagOptions,
            notes: list[str]) -> SignalStream:
    raw = np.asarray(s.values, np.float64)
    refuse_outside(raw, chosen, f"topic {s.topic} ({role})", f"--{role}-range")
    rng = chosen.map
    values, clipped = rng.apply(raw)
    if clipped:
        notes.append(f"{s.topic}: {clipped} {role} value(s) outside the range {rng} clipped")
    return SignalStream(s.times(opts.time_source, notes), values)


def plan_rosbag(bag: str | Path, runs_dir: str | Path, *, name: str | None = None,
                topics: TopicMap | None = None,
                options: RosbagOptions | None = None) -> PlannedRun:
    """Read and check a bag (topics, every signal and mode value); the run is written later.

    Raises SourceError naming the topic for a missing, mistyped or undecodable topic, and
    RunExistsError when the run name is taken.
    """
    opts = options or RosbagOptions()
    path = bag_path(bag)
    out = run_path(Path(runs_dir), run_name(name or path.resolve().stem))
    b = _Bag(path)
    try:
        found = b.topics()
        why: dict[str, str] = {}
        roles = resolve_topics(found, topics or TopicMap(), str(path),
                               samples=mode_samples(b, found), modes=_mode_names(opts), why=why)
        try:
            streams = _read_streams(b, roles, opts)
        except SourceError as e:
            raise SourceError(str(e) if str(e).startswith(str(path)) else f"{path}: {e}") \
                from None
        ros = 2 if b.reader.is2 else 1
        kind = f"MCAP file, ros{ros} profile" if path.is_file() and path.suffix == ".mcap" \
            else f"ROS{ros} bag"
    finally:
        b.close()
    notes: list[str] = []
    left_t = streams["left"].times(opts.time_source, notes)
    right_t = streams["right"].times(opts.time_source, notes) if "right" in streams else None
    ranges = {role: chosen_range(getattr(opts, f"{role}_range"), role)
              for role in ("steer", "motor")}
    try:
        steer = _signal(streams["steer"], ranges["steer"], "steer", opts, notes)
        motor = _signal(streams["motor"], ranges["motor"], "motor", opts, notes)
    except SourceError as e:
        raise SourceError(f"{path}: {e}") from None
    notes[:0] = [f"{role}: {roles[role]} read as {ranges[role]}" for role in ranges]
    notes += [f"{role}: {roles[role]} is the {role} mode (found {how})"
              for role, how in why.items()
              if role in ("behavioral", "operation") and roles.get(role)]
    modes = {role: ModeStream(streams[role].times(opts.time_source, notes),
                              np.asarray(streams[role].values, np.int64))
             for role in ("behavioral", "operation") if role in streams}
    attrs = {"import": {
        "importer": "rosbag", "bag": path.name, "ros_version": ros,
        "topics": {role: topic for role, topic in roles.items() if topic},
        "steer_range": str(ranges["steer"]), "motor_range": str(ranges["motor"]),
        "time_source": opts.time_source + " (header stamps where the messages carry them)",
        "behavioral_map": dict(opts.behavioral_map), "operation_map": dict(opts.operation_map),
    }}
    if right_t is None:
        attrs["stereo_from_mono"] = "one camera: its frame fills both sides (zero disparity)"

    def write(progress: Progress | None) -> IngestReport:
        cursors = [_FrameCursor(path, roles["left"])]
        if right_t is not None:
            cursors.append(_FrameCursor(path, roles["right"]))
        try:
            return ingest(
                out, left=FrameStream(left_t, cursors[0].get),
                right=None if right_t is None else FrameStream(right_t, cursors[1].get),
                steer=steer, motor=motor, behavioral=modes.get("behavioral"),
                operation=modes.get("operation"), default_behavioral=opts.default_behavioral,
                default_operation=opts.default_operation, size=opts.size,
                gap_factor=opts.gap_factor, source=f"{kind}: {path.name}", attrs=attrs,
                progress=progress, encoding=opts.encoding,
            )
        finally:
            for c in cursors:
                c.close()

    return PlannedRun(out, f"{path} ({kind})", int(left_t.size), write, notes)


__all__ = [
    "RosbagOptions",
    "TopicInfo",
    "TopicMap",
    "bag_path",
    "decode_image",
    "list_topics",
    "chosen_range",
    "plan_rosbag",
    "mode_samples",
    "signal_spans",
    "resolve_topics",
    "suggest_topics",
]
