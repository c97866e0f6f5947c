"""Opening a dataset's video: an MP4 file in the folder, decoded as MP4 and nothing else.

FFmpeg picks a demuxer by probing a file's contents, and some demuxers open other files: an HLS
playlist (`.m3u8`) or an ffconcat list names its parts by path or URL, so a LeRobot dataset's
`video_path` pointing at a playlist made the import decode a video outside the dataset (issue 25:
`file:///...mp4` and `../../...mp4` entries, 930 outside frames imported, exit 0). The folder
check covers only the playlist's own path. Here the file is opened by us (a regular file, no
URL protocol: FFmpeg reads it through PyAV's file object), its first box must be MP4's `ftyp`,
and the demuxer is fixed to MP4 with data references off, so no demuxer that follows paths or
URLs is ever chosen.
"""

from __future__ import annotations

import os
from typing import Any

from multinet.safe_open import open_regular

FORMAT = "mp4"  # what LeRobot writes (v2.1 and v3.0), and what `export lerobot` writes
# MP4's demuxer never opens another file with data references off (its default, said here)
OPTIONS = {"enable_drefs": "0", "protocol_whitelist": "file"}


class VideoFileError(ValueError):
    """The file is not an MP4 video; the message names it and why."""


class Mp4:
    """An `av` input container over an MP4 file, and the file object it reads (PyAV does not
    close a file object it was given): `close` closes both; usable in a `with`."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        import av

        self.file = open_regular(path, "video")
        try:
            head = self.file.read(12)
            if len(head) < 12 or head[4:8] != b"ftyp":
                raise VideoFileError(f"{path}: not an MP4 video (no ftyp box at its start: a "
                                     "playlist, a concat list or another format is not read)")
            self.file.seek(0)
            self.container = av.open(self.file, format=FORMAT, options=OPTIONS)
        except BaseException:
            self.file.close()
            raise

    def close(self) -> None:
        self.container.close()
        self.file.close()

    def __enter__(self) -> Any:
        return self.container

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["FORMAT", "Mp4", "VideoFileError"]
