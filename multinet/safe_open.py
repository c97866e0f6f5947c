"""Opening a file from a data folder: only a regular file, and never waiting on one.

A workspace or a dataset may come from someone else; a tar archive carries named pipes and
devices as easily as files. `open()` on a FIFO blocks until a writer appears, so one named
`runs/<run>.labels.json` would hold a server thread forever (issue 25: 40 such requests took
every worker and `/health` stopped answering). Every read of a data file goes through here: the
file is opened with O_NONBLOCK (a FIFO opens at once instead of waiting), checked with `fstat` on
the descriptor it was opened as (no window between check and open), and refused unless it is a
regular file. Libraries that open by path themselves (h5py, safetensors) get `check_regular`
first. Symbolic links are `multinet.links`' concern; this module follows them and checks what
they lead to.
"""

from __future__ import annotations

import fcntl
import os
import stat
from pathlib import Path
from typing import BinaryIO

_KINDS = {stat.S_IFIFO: "a named pipe (FIFO)", stat.S_IFDIR: "a folder",
          stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device",
          stat.S_IFSOCK: "a socket"}


class NotRegularFile(OSError):
    """A data file is a FIFO, device, socket or folder; the message names it and what it is."""


def _refuse(path: Path, st: os.stat_result, what: str) -> None:
    if not stat.S_ISREG(st.st_mode):
        kind = _KINDS.get(stat.S_IFMT(st.st_mode), "not a regular file")
        raise NotRegularFile(f"{path}: the {what} is {kind}, not a regular file; it is not read")


def check_regular(path: str | os.PathLike[str], what: str = "file") -> os.stat_result:
    """The file's stat when it is a regular file (links followed), else NotRegularFile.

    For libraries that open by path (h5py, safetensors): they would block on a FIFO.
    """
    p = Path(path)
    st = os.stat(p)
    _refuse(p, st, what)
    return st


def open_regular(path: str | os.PathLike[str], what: str = "file") -> BinaryIO:
    """The file opened for binary reading, when it is a regular file, else NotRegularFile.

    O_NONBLOCK makes a FIFO open at once (no writer needed), so the check never waits; it is
    cleared again so reads of the regular file behave as usual.
    """
    p = Path(path)
    fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        _refuse(p, os.fstat(fd), what)
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | os.PathLike[str], limit: int, what: str = "file") -> bytes:
    """Up to `limit + 1` bytes of a regular file (the caller tells "over the limit" by length)."""
    with open_regular(path, what) as fh:
        return fh.read(limit + 1)


__all__ = ["NotRegularFile", "check_regular", "open_regular", "read_regular"]
