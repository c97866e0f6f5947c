"""Symbolic links in a data folder: followed only where they stay inside it; our own files never.

A workspace may come from someone else, links and all. The data a person brings (run files,
checkpoints) may be links that stay inside the folder; one that leads out is treated as absent,
so nothing outside is read or served. The files this program writes beside them (label
sidecars, lock files, resume states, session marks) are never links when we made them: one there
was put by someone else, and following it would read, or create, a file anywhere.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path


class LinkError(ValueError):
    """A file of ours is a symbolic link; the message names it."""


def stays_inside(path: Path, root: Path) -> bool:
    """True when `path`, with every symlink resolved, lies inside `root` (resolved too)."""
    try:
        return Path(path).resolve().is_relative_to(Path(root).resolve())
    except (OSError, RuntimeError):  # symlink loops
        return False


def refuse_link(path: Path, what: str) -> None:
    """Raise LinkError when `path` (a file this program writes) is a symbolic link."""
    if Path(path).is_symlink():
        raise LinkError(f"{path}: the {what} is a symbolic link; it is read and written only as "
                        "a plain file (remove the link)")


def open_lock(path: Path, what: str = "lock file") -> int:
    """Open (creating) a lock file without following a link; the caller closes the descriptor."""
    flags = os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | getattr(os, "O_NOFOLLOW", 0)
    try:
        return os.open(path, flags, 0o644)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise LinkError(f"{path}: the {what} is a symbolic link; it is used only as a plain "
                            "file (remove the link)") from None
        raise


__all__ = ["LinkError", "open_lock", "refuse_link", "stays_inside"]
