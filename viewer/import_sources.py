"""Where the page may import from: the user's home, and what a path there holds.

The page's Import tab names a tub, bag, `.mcap` file or LeRobot dataset on this machine. The
server reads only under the home folder of the user it runs as: a path is expanded (`~`),
taken from the home folder when relative, and resolved (symlinks followed, `..` folded) before
it is checked, so a link inside home that points at /etc is refused like /etc itself. The same
rule serves the path box's completion (`browse`), the mapping preview (`preview`, `--list`'s
lines) and the import job (viewer/import_job.py).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

SOURCES = ("donkeycar", "rosbag", "lerobot")
MAX_ENTRIES = 200  # completion lists this many names of a folder at most


class ImportSourceError(ValueError):
    """A path the page may not import from, or that holds no importable source; says why."""


def home() -> Path:
    """The home folder of the user the server runs as (resolved)."""
    return Path(os.path.expanduser("~")).resolve()


def source_path(text: str) -> Path:
    """The resolved path `text` names, when it exists under the home folder; else raise."""
    if not text or "\x00" in text:
        raise ImportSourceError("give a path under your home folder, e.g. ~/data/tub")
    root = home()
    try:  # a name the system refuses (too long, a loop of links) is bad input, not a 500
        raw = Path(os.path.expanduser(text))
        path = (raw if raw.is_absolute() else root / raw).resolve()
        inside = path == root or root in path.parents
        exists = inside and path.exists()
    except (OSError, RuntimeError) as e:
        raise ImportSourceError(f"{text[:80]!r}: not a path here ({type(e).__name__})") from None
    if not inside:
        raise ImportSourceError(f"{text!r} is outside your home folder {root}; the page "
                                "imports only from under it")
    if not exists:
        raise ImportSourceError(f"no such file or folder: {text}")
    return path


def source_kind(path: Path) -> str | None:
    """Which importer reads `path`: lerobot, donkeycar, rosbag, or None."""
    if path.is_dir():
        if (path / "meta" / "info.json").is_file():
            return "lerobot"
        if (path / "manifest.json").is_file() or (path / "meta.json").is_file():
            return "donkeycar"
        if (path / "metadata.yaml").is_file():
            return "rosbag"
        return None
    return "rosbag" if path.suffix in (".bag", ".mcap") else None


def _shown(path: Path, root: Path) -> str:
    return "~" if path == root else f"~/{path.relative_to(root).as_posix()}"


def browse(text: str) -> dict[str, Any]:
    """Completion of a path box: the folder `text` names (or the folder of its last part) and
    its entries that start with that part, each with the importer that reads it, if any."""
    root = home()
    text = text or "~/"
    if text.endswith("/") or text == "~":
        folder_text, prefix = text, ""
    else:
        folder_text, _, prefix = text.rpartition("/")
        folder_text = folder_text or ("/" if text.startswith("/") else "~")
    folder = source_path(folder_text)
    if not folder.is_dir():
        raise ImportSourceError(f"{folder_text} is not a folder")
    entries = []
    for child in sorted(folder.iterdir(), key=lambda p: p.name.lower()):
        if not child.name.startswith(prefix) or (child.name.startswith(".") and
                                                 not prefix.startswith(".")):
            continue
        try:
            resolved = child.resolve()
        except OSError:
            continue
        if resolved != root and root not in resolved.parents:
            continue  # a link out of home: not offered
        entries.append({"name": child.name, "path": _shown(child, root)
                        + ("/" if resolved.is_dir() and source_kind(resolved) is None else ""),
                        "folder": resolved.is_dir(), "source": source_kind(resolved)})
        if len(entries) >= MAX_ENTRIES:
            break
    return {"folder": _shown(folder, root), "entries": entries}


def preview(source: str | None, text: str) -> dict[str, Any]:
    """`import SOURCE --list`'s lines for the path, and the map it would use (role -> name)."""
    path = source_path(text)
    kind = source or source_kind(path)
    if kind not in SOURCES:
        raise ImportSourceError(f"{text}: not a DonkeyCar tub, ROS bag, .mcap file or LeRobot "
                                "dataset")
    if kind == "donkeycar":
        return {"source": kind, "path": _shown(path, home()), "map": {},
                "lines": [f"{path}: a DonkeyCar tub; user/angle and user/throttle in [-1, 1], "
                          "user/mode as the operation mode (docs/IMPORT.md)"]}
    from multinet.importers.common import SourceError

    try:
        if kind == "lerobot":
            from multinet.importers.lerobot import FeatureMap, LeRobotOptions
            from viewer.commands.import_lerobot import feature_lines

            lines, mapping = feature_lines(path, FeatureMap(), LeRobotOptions())
        else:
            from multinet.importers.rosbag import RosbagOptions, TopicMap
            from viewer.commands.import_ import topic_lines

            lines, mapping = topic_lines(path, TopicMap(), RosbagOptions())
    except SourceError as e:
        raise ImportSourceError(str(e)) from None
    return {"source": kind, "path": _shown(path, home()), "map": mapping, "lines": lines}


__all__ = ["ImportSourceError", "SOURCES", "browse", "home", "preview", "source_kind",
           "source_path"]
