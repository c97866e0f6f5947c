"""Durable renames: the last step of every atomic write in the project.

Run files, label sidecars, checkpoints and recordings are all written under a temporary name,
fsynced, and renamed into place. The rename itself lives in the folder's entry, so the folder is
fsynced too; without that a power cut can lose a rename that already "happened".
"""

from __future__ import annotations

import os
from pathlib import Path


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """Flush a folder's entries to disk; skipped where the file system cannot (some mounts)."""
    try:
        fd = os.open(Path(path), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
