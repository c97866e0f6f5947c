"""A bare `.mcap` file of the ros1 profile, read with the `mcap` library's reader.

rosbags reads a bare `.mcap` of the ros2 profile itself (its rosbag2 reader opens the file
without a `metadata.yaml`), but refuses the ros1 profile ("Profile is not ros2"). For that
profile this reader lists the channels from the file's summary and hands the raw ROS1-serialized
bytes to rosbags' ROS1 typestore, so a message from a ROS1-profile MCAP is decoded by the same
code, into the same classes, as one from a ROS1 `.bag`. It offers the part of rosbags'
`AnyReader` that `multinet.importers.rosbag` uses (`topics`, `connections`, `messages`,
`deserialize`, `is2`).

`mcap` is in the optional extra `import`; without it, a SourceError says how to install it.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from multinet.importers.common import SourceError

MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Channel:
    """What rosbags calls a connection: one topic with its ROS2-style type name."""

    id: int
    topic: str
    msgtype: str
    msgcount: int


def _reader_lib() -> Any:
    try:
        from mcap.reader import make_reader
    except ImportError:
        raise SourceError("reading .mcap files needs the mcap library: "
                          "pip install 'multinet-view[import]'") from None
    return make_reader


def mcap_profile(path: Path) -> str:
    """The profile in an MCAP file's header ('ros1', 'ros2', '' or another)."""
    make_reader = _reader_lib()
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise SourceError(f"{path}: not an MCAP file (its first bytes are not MCAP's magic)")
        f.seek(0)
        try:
            return str(make_reader(f).get_header().profile)
        except Exception as e:  # the mcap library raises several types for broken files
            raise SourceError(f"{path}: not a readable MCAP file ({e})") from None


def ros2_name(name: str) -> str:
    """'std_msgs/Float32' (ROS1) as rosbags' 'std_msgs/msg/Float32'."""
    pkg, _, base = name.rpartition("/")
    return name if "/msg/" in name or not pkg else f"{pkg}/msg/{base}"


class McapRos1Reader:
    """An MCAP file of the ros1 profile, with the AnyReader interface the importer uses."""

    is2 = False

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[bytes] | None = None
        self._reader: Any = None
        self.connections: list[Channel] = []
        self.topics: dict[str, Channel] = {}
        self._store: Any = None

    def open(self) -> None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        make_reader = _reader_lib()
        self._file = open(self.path, "rb")
        self._reader = make_reader(self._file, validate_crcs=True)
        summary = self._reader.get_summary()
        if summary is None:
            raise SourceError(f"{self.path}: the MCAP file has no summary (was it closed?)")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        self._store = get_typestore(Stores.ROS1_NOETIC)
        types: dict[str, Any] = {}
        for cid, ch in sorted(summary.channels.items()):
            schema = summary.schemas.get(ch.schema_id)
            if schema is None or ch.message_encoding != "ros1" or schema.encoding != "ros1msg":
                raise SourceError(f"{self.path}: topic {ch.topic} is not ROS1-encoded "
                                  f"({ch.message_encoding or 'no encoding'})")
            msgtype = ros2_name(schema.name)
            if msgtype not in self._store.types:
                types.update(get_types_from_msg(schema.data.decode(), msgtype))
            self.connections.append(Channel(cid, ch.topic, msgtype, int(counts.get(cid, 0))))
        if types:
            self._store.register(types)
        self.topics = {c.topic: c for c in self.connections}

    def messages(self, connections: Iterable[Channel] = ()) -> Iterator[tuple[Channel, int, bytes]]:
        """(channel, log time ns, raw bytes) in log-time order for the given channels."""
        by_id = {c.id: c for c in connections}
        for _, channel, message in self._reader.iter_messages(
                topics=[c.topic for c in by_id.values()], log_time_order=True):
            yield by_id[channel.id], int(message.log_time), message.data

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._store.deserialize_ros1(raw, msgtype)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file = self._reader = None


__all__ = ["McapRos1Reader", "mcap_profile", "ros2_name"]
