"""Compressed chunks of ROS bags and MCAP files, bounded before any reader decompresses them.

The readers we use (the `mcap` library, rosbags' ROS1 and MCAP readers) decompress a whole chunk
in one call, before any size is checked: a 65 KB MCAP file whose one zstd chunk expands to 2 GiB
took `import rosbag` past 4 GiB (issue 25). So before a reader opens a file, every compressed
chunk is checked here: its declared uncompressed size is at most MAX_CHUNK_BYTES, its data
at most that plus a margin, a frame header's own content size (zstd, lz4) no more than the
chunk declares, and then the data is decompressed as a stream, a megabyte at a time, counting,
and refused the moment it passes what the chunk declared. No more than one piece of output is
held (beside the compressed data, at most the cap), so the check costs a pass of decompression
and little memory (zstd and lz4 run at hundreds of MB/s). Once a file passed, a reader's
whole-chunk decompression allocates at most the declared size, which is at most the cap.

ROS2 bags compressed by rosbag2 (`compression_mode: file` or `message`) are refused: rosbags
decompresses them whole (a file into a temporary folder, a message in one call).
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from multinet.importers.common import SourceError
from multinet.safe_open import NotRegularFile, check_regular, open_regular

MAX_CHUNK_BYTES = 64 << 20  # one chunk decompressed; writers make about 1 MB (MCAP, ROS1)
MARGIN = 1 << 20  # incompressible data grows a little when compressed
PIECE = 1 << 20  # decompressed at a time while counting
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_CHUNK, _MCAP_FOOTER = 0x06, 0x02
_ROS1_CHUNK = 0x05
MAX_ROS1_HEADER = 16 << 20  # a record header (a connection's is its message definition)


def check_bag_chunks(path: Path) -> None:
    """Raise SourceError for a chunk of the bag (file or ROS2 folder) over the bounds."""
    try:
        if path.is_dir():
            for entry in sorted(path.iterdir()):  # a FIFO as metadata or storage would block
                check_regular(entry, "bag's file")
            _refuse_rosbag2_compression(path)
            for entry in sorted(path.iterdir()):
                if entry.suffix == ".mcap":
                    check_file_chunks(entry)
            return
        check_file_chunks(path)
    except NotRegularFile as e:
        raise SourceError(str(e)) from None


def check_file_chunks(path: Path) -> None:
    """Every chunk of one .mcap or ROS1 .bag file within the bounds (other files: nothing)."""
    with open_regular(path, "bag") as fh:
        magic = fh.read(len(ROSBAG_MAGIC))
        if magic.startswith(MCAP_MAGIC):
            fh.seek(len(MCAP_MAGIC))
            chunks = _mcap_chunks(fh)
        elif magic == ROSBAG_MAGIC:
            chunks = _ros1_chunks(fh)
        else:
            return  # not ours to judge: the reader says what the file is not
        for offset, compression, declared, size in chunks:
            _check_chunk(fh, path, offset, compression, declared, size)


def _mcap_chunks(fh: BinaryIO) -> Iterator[tuple[int, str, int, int]]:
    """(offset of the data, compression, declared uncompressed size, data length) per chunk.

    A record that does not fit the file ends the walk: the reader reports the damage.
    """
    while True:
        start = fh.tell()
        head = fh.read(9)
        if len(head) < 9:
            return
        opcode, length = struct.unpack("<BQ", head)
        if opcode == _MCAP_FOOTER:
            return
        if opcode == _MCAP_CHUNK:
            fixed = fh.read(32)
            if len(fixed) < 32:
                return
            _, _, declared, _, name_len = struct.unpack("<QQQII", fixed)
            if name_len > 64:
                return
            compression = fh.read(name_len).decode("utf-8", "replace")
            size_raw = fh.read(8)
            if len(size_raw) < 8:
                return
            yield fh.tell(), compression, declared, struct.unpack("<Q", size_raw)[0]
        fh.seek(start + 9 + length)


def _ros1_chunks(fh: BinaryIO) -> Iterator[tuple[int, str, int, int]]:
    """The same for a ROS1 bag's records: header length, fields, data length, data."""
    while True:
        start = fh.tell()
        raw = fh.read(4)
        if len(raw) < 4:
            return
        header_len = struct.unpack("<I", raw)[0]
        if header_len > MAX_ROS1_HEADER:
            return
        fields = _ros1_fields(fh.read(header_len))
        raw = fh.read(4)
        if len(raw) < 4:
            return
        data_len = struct.unpack("<I", raw)[0]
        if fields.get("op") == bytes([_ROS1_CHUNK]) and len(fields.get("size", b"")) == 4:
            yield (fh.tell(), fields.get("compression", b"none").decode("utf-8", "replace"),
                   struct.unpack("<I", fields["size"])[0], data_len)
        fh.seek(start + 8 + header_len + data_len)


def _ros1_fields(header: bytes) -> dict[str, bytes]:
    out, at = {}, 0
    while at + 4 <= len(header):
        n = struct.unpack_from("<I", header, at)[0]
        name, _, value = header[at + 4 : at + 4 + n].partition(b"=")
        out[name.decode("utf-8", "replace")] = value
        at += 4 + n
    return out


def _check_chunk(fh: BinaryIO, path: Path, offset: int, compression: str, declared: int,
                 size: int) -> None:
    where = f"{path}: the chunk at byte {offset}"
    if compression in ("", "none"):
        return  # read as it is on disk: the file's own bytes bound it
    if declared > MAX_CHUNK_BYTES:
        raise SourceError(f"{where} declares {declared:,} bytes uncompressed, more than the "
                          f"{MAX_CHUNK_BYTES >> 20} MiB a chunk may hold; it is not decompressed")
    if size > MAX_CHUNK_BYTES + MARGIN:
        raise SourceError(f"{where} holds {size:,} compressed bytes, more than a chunk of at most "
                          f"{MAX_CHUNK_BYTES >> 20} MiB needs; it is not decompressed")
    pieces = _DECOMPRESSORS.get(compression)
    if pieces is None:
        return  # the reader refuses a compression it does not know
    fh.seek(offset)
    data = fh.read(size)
    total = 0
    try:
        for n in pieces(data, declared):
            total += n
            if total > declared:
                raise SourceError(f"{where} expands past the {declared:,} bytes it declares "
                                  f"uncompressed ({compression}: a decompression bomb); it is "
                                  "refused")
    except SourceError:
        raise
    except Exception as e:  # each library raises its own type for damaged data
        raise SourceError(f"{where} is damaged ({compression}: {e})") from None


def _zstd_pieces(data: bytes, declared: int) -> Iterator[int]:
    import zstandard

    if zstandard.frame_content_size(data) > declared:  # -1: not in the frame header
        yield zstandard.frame_content_size(data)
        return
    with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True) as r:
        while piece := r.read(PIECE):
            yield len(piece)


def _lz4_pieces(data: bytes, declared: int) -> Iterator[int]:
    import lz4.frame

    content = lz4.frame.get_frame_info(data).get("content_size") or 0
    if content > declared:
        yield content
        return
    d = lz4.frame.LZ4FrameDecompressor()
    yield len(d.decompress(data, max_length=PIECE))
    while not d.eof and not d.needs_input:
        yield len(d.decompress(b"", max_length=PIECE))


def _bz2_pieces(data: bytes, declared: int) -> Iterator[int]:
    d = bz2.BZ2Decompressor()
    yield len(d.decompress(data, max_length=PIECE))
    while not d.eof and not d.needs_input:
        yield len(d.decompress(b"", max_length=PIECE))


_DECOMPRESSORS: dict[str, Callable[[bytes, int], Iterator[int]]] = {
    "zstd": _zstd_pieces, "lz4": _lz4_pieces, "bz2": _bz2_pieces}


def _refuse_rosbag2_compression(folder: Path) -> None:
    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return
    from ruamel.yaml import YAML

    try:
        with open_regular(meta, "bag metadata") as fh:
            info = YAML(typ="safe").load(fh.read(1 << 20))
        mode = str(info["rosbag2_bagfile_information"].get("compression_mode") or "")
    except Exception:  # noqa: BLE001 - rosbags reads it again and says what is wrong
        return
    if mode.lower() not in ("", "none"):
        raise SourceError(f"{folder}: the bag is compressed by rosbag2 (compression_mode "
                          f"{mode!r}), which is read only whole, unbounded; decompress it first "
                          "(ros2 bag decompress) and import the result")


__all__ = ["MAX_CHUNK_BYTES", "check_bag_chunks", "check_file_chunks"]
