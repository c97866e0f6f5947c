"""Decompression bombs in MCAP and ROS1 bag chunks: refused with one line, in bounded memory.

Issue 25: a 65 KB MCAP file whose one zstd chunk expands to 2 GiB took `import rosbag` (and
`--list`) past 4 GiB, because the readers decompress a chunk whole before any size is checked.
The bombs are written here at test time, with a streaming compressor (2 GiB of zeros never sit
in memory), around a real MCAP layout (header, schema, channel, chunk, summary with a chunk
index) that the `mcap` library opens.
"""

from __future__ import annotations

import io
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Schema,
    Statistics,
)

from multinet.importers import SourceError
from multinet.importers.bag_chunks import MAX_CHUNK_BYTES, check_file_chunks

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
BOMB = 2 << 30  # bytes a chunk expands to
RSS_BOUND = 1 << 30  # the CLI's peak resident memory on a bomb; it took > 4 GiB before
DATA_LIMIT = 3 << 30  # the child's heap limit, so a regression fails instead of taking the host


def _zeros_zstd(n: int, *, frame_size: bool) -> bytes:
    """A zstd frame of one MCAP Message record whose data is n zeros, compressed as a stream."""
    record = struct.pack("<BQHIQQ", 0x05, 2 + 4 + 8 + 8 + n, 1, 0, 1, 1)
    out = io.BytesIO()
    cctx = zstandard.ZstdCompressor(level=1, write_content_size=frame_size)
    with cctx.stream_writer(out, size=len(record) + n if frame_size else -1,
                            closefd=False) as w:
        w.write(record)
        piece = bytes(16 << 20)
        for _ in range(n // len(piece)):
            w.write(piece)
    return out.getvalue()


def _mcap(path: Path, data: bytes, declared: int) -> Path:
    """A ros1-profile MCAP file: one String channel and one zstd chunk holding `data`.

    A String topic named `/mode` is sampled for mode names by `import` and `--list` alike, so
    both read (and, before the bound, decompressed) the chunk."""
    b = RecordBuilder()
    b.write(b"\x89MCAP0\r\n")
    Header(profile="ros1", library="bomb").write(b)
    schema = Schema(id=1, name="std_msgs/String", encoding="ros1msg", data=b"string data")
    channel = Channel(id=1, topic="/mode", message_encoding="ros1", metadata={}, schema_id=1)
    schema.write(b)
    channel.write(b)
    start = b.count
    Chunk(compression="zstd", data=data, message_start_time=1, message_end_time=1,
          uncompressed_crc=0, uncompressed_size=declared).write(b)
    length = b.count - start
    DataEnd(data_section_crc=0).write(b)
    summary = b.count
    schema.write(b)
    channel.write(b)
    Statistics(message_count=1, schema_count=1, channel_count=1, attachment_count=0,
               metadata_count=0, chunk_count=1, message_start_time=1, message_end_time=1,
               channel_message_counts={1: 1}).write(b)
    ChunkIndex(message_start_time=1, message_end_time=1, chunk_start_offset=start,
               chunk_length=length, message_index_offsets={}, message_index_length=0,
               compression="zstd", compressed_size=len(data),
               uncompressed_size=declared).write(b)
    Footer(summary_start=summary, summary_offset_start=0, summary_crc=0).write(b)
    b.write(b"\x89MCAP0\r\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b.end())
    return path


@pytest.fixture(scope="module")
def bombs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The attack in three forms: the chunk declares its true size (2 GiB), or a small one
    with or without the zstd frame's own content size."""
    folder = tmp_path_factory.mktemp("bombs")
    bare, sized = _zeros_zstd(BOMB, frame_size=False), _zeros_zstd(BOMB, frame_size=True)
    return {"honest": _mcap(folder / "honest.mcap", sized, BOMB + 30),
            "small": _mcap(folder / "small.mcap", bare, 4096),
            "small-frame-says": _mcap(folder / "framed.mcap", sized, 4096)}


def _cli_rss(*args: object) -> tuple[subprocess.CompletedProcess, int]:
    """The CLI's result and its peak resident memory in bytes (getrusage of the waited child,
    measured in a wrapper process so no earlier child counts)."""
    wrapper = ("import resource, subprocess, sys\n"
               f"resource.setrlimit(resource.RLIMIT_DATA, ({DATA_LIMIT}, {DATA_LIMIT}))\n"
               "done = subprocess.run(sys.argv[1:])\n"
               "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr)\n"
               "sys.exit(done.returncode)\n")
    done = subprocess.run([sys.executable, "-c", wrapper, sys.executable, "-m", "viewer.cli",
                           *map(str, args)], capture_output=True, text=True, timeout=600)
    *rest, rss = done.stderr.strip().splitlines()
    done.stderr = "\n".join(rest)
    return done, int(rss) * 1024  # ru_maxrss is in KiB on Linux


@pytest.mark.parametrize("kind", ["honest", "small", "small-frame-says"])
@pytest.mark.parametrize("listing", [False, True])
def test_an_mcap_chunk_bomb_exits_2_in_bounded_memory(bombs, tmp_path: Path, kind: str,
                                                      listing: bool) -> None:
    bomb = bombs[kind]
    assert bomb.stat().st_size < 128 << 10  # the issue's ~65 KB file
    flags = ["--list"] if listing else ["--out", tmp_path / "ws"]
    done, rss = _cli_rss("import", "rosbag", bomb, *flags)
    print(f"{kind} {'--list' if listing else 'import'}: peak RSS {rss / 2**20:.0f} MiB")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(errors) == 1 and errors[0].startswith("multinet-view import: "), errors
    assert str(bomb) in errors[0] and "chunk at byte" in errors[0], errors[0]
    assert rss < RSS_BOUND, rss
    assert not (tmp_path / "ws" / "runs").exists() or not any((tmp_path / "ws" / "runs").iterdir())


@pytest.mark.parametrize("fixture", ["car_ros1.mcap", "car_ros2.mcap", "car_ros1.bag",
                                     "car_ros2_mcap/car_ros2_mcap.mcap"])
def test_the_fixtures_chunks_pass(fixture: str) -> None:
    check_file_chunks(FIXTURES / fixture)  # real writers' chunks are within every bound


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_a_ros1_chunk_larger_than_it_declares_is_refused(tmp_path: Path,
                                                         compression: str) -> None:
    """A real ROS1 bag (rosbags' writer, bz2 or lz4 chunks) whose chunk header's `size` says
    less than its data expands to: refused before a reader decompresses it whole."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    bag = tmp_path / f"{compression}.bag"
    w = Writer(bag)
    w.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
    with w:
        conn = w.add_connection("/steer", "std_msgs/msg/Float32", typestore=store)
        for k in range(200):
            m = store.types["std_msgs/msg/Float32"](data=float(k))
            w.write(conn, 10**9 + k, store.serialize_ros1(m, m.__msgtype__))
    check_file_chunks(bag)  # as written: within the bounds
    raw = bag.read_bytes()
    at = raw.index(b"size=") + 5
    bag.write_bytes(raw[:at] + struct.pack("<I", 16) + raw[at + 4:])
    with pytest.raises(SourceError, match="expands past the 16 bytes it declares"):
        check_file_chunks(bag)
    bag.write_bytes(raw[:at] + struct.pack("<I", MAX_CHUNK_BYTES + 1) + raw[at + 4:])
    with pytest.raises(SourceError, match="more than the 64 MiB a chunk may hold"):
        check_file_chunks(bag)


def test_a_compressed_rosbag2_is_refused_with_one_line(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    bag = tmp_path / "zbag"
    w = Writer(bag, version=9)
    w.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
    with w:
        conn = w.add_connection("/steer", "std_msgs/msg/Float32", typestore=store)
        m = store.types["std_msgs/msg/Float32"](data=1.0)
        w.write(conn, 10**9, store.serialize_cdr(m, m.__msgtype__))
    done, _ = _cli_rss("import", "rosbag", bag, "--list")
    assert done.returncode == 2, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(errors) == 1 and "compression_mode 'message'" in errors[0], errors



@pytest.mark.parametrize("where", ["file", "folder"])
def test_a_fifo_bag_is_refused_at_once(tmp_path: Path, where: str) -> None:
    """A named pipe as the bag, or as a ROS2 bag's storage file: one line, no wait."""
    import shutil

    if where == "file":
        bag = tmp_path / "pipe.mcap"
        os.mkfifo(bag)
    else:
        bag = tmp_path / "car_ros2_sqlite"
        shutil.copytree(FIXTURES / "car_ros2_sqlite", bag)
        (bag / "car_ros2_sqlite.db3").unlink()
        os.mkfifo(bag / "car_ros2_sqlite.db3")
    done, _ = _cli_rss("import", "rosbag", bag, "--list")
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert len(errors) == 1 and "named pipe (FIFO)" in errors[0], errors
