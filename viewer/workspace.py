"""The workspace: the one data folder the server reads and writes, and the only paths it serves.

A workspace holds `runs/` (run files and their label sidecars), `models/` (checkpoints),
`results/` (experiments), `recordings/` (.rrd) and the server's own `jobs/` and `.cache/`.
Requests never name paths: they name runs, files and results by short names that are looked up
in listings of these folders, and every path is checked to resolve (symlinks followed) inside the
workspace, so `..`, absolute paths, encoded forms and symlinks pointing out all fail the same way.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from multinet.links import stays_inside
from multinet.recovery import process_alive
from multinet.runs import RUN_SUFFIX
from viewer.names import NAME_RE  # one rule for request names and names that become paths

SUBFOLDER_JOIN = "--"  # runs/dagger/r1.h5 is named "dagger--r1"
FOLDERS = ("runs", "models", "results", "recordings")
PACKAGE_ROOT = Path(__file__).resolve().parent.parent  # the checkout (editable install)
# Our temporary files, and only ours: `.<name>.<pid>.<8 hex>.partial` (RunWriter, .rrd export),
# `.<name>.<random>.tmp` (checkpoints, labels, job records, the prediction cache).
PARTIAL_RE = re.compile(r"^\..+\.(\d+)\.[0-9a-f]{8}\.partial$")
TMP_RE = re.compile(r"^\..+\.tmp$")
TMP_STALE_S = 600.0  # a .tmp lives for the seconds of one write; older ones were left behind
KEEP_PARTIALS = ("runs/live",)  # a killed live drive's .partial is recovered, not removed


class WorkspaceError(ValueError):
    """The workspace folder is missing or unusable; the message says which and what to do."""


class OutsideWorkspaceError(ValueError):
    """A name or path would lead outside the workspace (or is not a valid name at all)."""


def valid_name(name: str) -> bool:
    """True for names a request may use (file stems, result folders, recordings)."""
    return bool(NAME_RE.match(name))


def sample_data_dir() -> Path:
    """`sample_data/` of this checkout: the workspace shipped with the code."""
    return PACKAGE_ROOT / "sample_data"


def web_dir() -> Path:
    """`web/` of this checkout: the static page the server shows at `/`."""
    return PACKAGE_ROOT / "web"


def user_data_dir() -> Path:
    """`$XDG_DATA_HOME/multinet-view` (default `~/.local/share/multinet-view`)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "multinet-view"


def default_workspace(data_dir: Path | None = None, sample: Path | None = None) -> Path:
    """The user's workspace, copied from `sample_data/` on first use; the original is untouched.

    The copy is made under a temporary name and renamed into place, so an interrupted first run
    leaves no half workspace behind (the next run copies again).
    """
    target = (data_dir or user_data_dir()) / "workspace"
    if target.is_dir():
        return target
    source = sample or sample_data_dir()
    if not source.is_dir():
        raise WorkspaceError(
            f"no workspace given and no sample data at {source}; "
            "pass a workspace folder: multinet-view serve WORKSPACE"
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".workspace.{uuid.uuid4().hex[:8]}.partial")
    shutil.copytree(source, tmp, symlinks=False)
    try:
        os.rename(tmp, target)
    except OSError:  # another server made it meanwhile: use theirs
        shutil.rmtree(tmp, ignore_errors=True)
    return target


@dataclass(frozen=True)
class Workspace:
    """A data folder; all lookups by name go through here."""

    root: Path

    @staticmethod
    def open(path: str | os.PathLike[str], *, create: bool = True) -> Workspace:
        root = Path(path).expanduser()
        if not root.exists() and not create:
            raise WorkspaceError(f"no such workspace folder: {root}")
        if root.exists() and not root.is_dir():
            raise WorkspaceError(f"{root} is a file, not a folder; give a workspace folder")
        root.mkdir(parents=True, exist_ok=True)
        for name in (*FOLDERS, "jobs"):
            (root / name).mkdir(exist_ok=True)
        return Workspace(root.resolve())

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    @property
    def models(self) -> Path:
        return self.root / "models"

    @property
    def results(self) -> Path:
        return self.root / "results"

    @property
    def recordings(self) -> Path:
        return self.root / "recordings"

    @property
    def jobs(self) -> Path:
        return self.root / "jobs"

    @property
    def cache(self) -> Path:
        return self.root / ".cache"

    def inside(self, path: Path) -> bool:
        """True when `path`, with every symlink resolved, lies inside the workspace.

        The one rule for links (multinet.links): data may link within the workspace; a link
        that leaves it is treated as absent, everywhere the server looks.
        """
        return stays_inside(path, self.root)

    def remove_leftovers(self, *, now: float | None = None) -> list[Path]:
        """Delete the temporary files that interrupted writes left; returns what was removed.

        Only our own patterns (PARTIAL_RE, TMP_RE), only regular files inside the workspace
        (links are never followed nor removed), and never a file still being written: a
        `.partial` whose writer process is alive stays, and so does a young `.tmp`. A killed
        live drive's `.partial` under runs/live/ stays too: the live drive recovers it.
        """
        now = time.time() if now is None else now
        keep = [self.root / k for k in KEEP_PARTIALS]
        removed: list[Path] = []
        for folder, _dirs, files in os.walk(self.root):  # does not descend into linked folders
            for name in files:
                path = Path(folder) / name
                if _is_leftover(path, name, now, keep):
                    try:
                        path.unlink()
                    except OSError:
                        continue
                    removed.append(path)
        return removed

    def resolve(self, relative: str) -> Path:
        """A user-given relative path (job options) as a path inside the workspace, or raise.

        Absolute paths, `..` components and symlinks that lead out are refused.
        """
        p = Path(relative)
        if p.is_absolute() or ".." in p.parts or "\x00" in relative or relative.startswith("~"):
            raise OutsideWorkspaceError(  # `~` too: a command may expand it to a home folder
                f"{relative!r} is outside the workspace: give a path relative to it, "
                "without '..' or '~'"
            )
        full = self.root / p
        if not self.inside(full):
            raise OutsideWorkspaceError(f"{relative!r} leads outside the workspace")
        return full

    def run_index(self) -> dict[str, Path]:
        """Run name -> run file, for every run file under runs/ that a request may name."""
        index: dict[str, Path] = {}
        for path in sorted(self.runs.rglob(f"*{RUN_SUFFIX}")):
            rel = path.relative_to(self.runs).with_suffix("")
            if any(part.startswith(".") for part in rel.parts):
                continue  # partial files, hidden folders
            name = SUBFOLDER_JOIN.join(rel.parts)
            if valid_name(name) and path.is_file() and self.inside(path):
                index.setdefault(name, path)
        return index

    def file_in(self, folder: Path, name: str) -> Path:
        """`folder/name` when `name` is a valid name of a regular file in it, else raise."""
        if not valid_name(name):
            raise OutsideWorkspaceError(f"{name!r} is not a valid file name")
        path = folder / name
        if not (self.inside(path) and path.is_file()):
            raise FileNotFoundError(name)
        return path

    def listing(self, folder: Path, suffixes: tuple[str, ...] = ()) -> list[Path]:
        """Regular files directly in `folder` with valid names (and given suffixes), sorted."""
        if not folder.is_dir():
            return []
        return sorted(
            p
            for p in folder.iterdir()
            if valid_name(p.name)
            and p.is_file()
            and self.inside(p)
            and (not suffixes or p.name.endswith(suffixes))
        )


def _is_leftover(path: Path, name: str, now: float, keep: list[Path]) -> bool:
    partial, tmp = PARTIAL_RE.match(name), TMP_RE.match(name)
    if not (partial or tmp):
        return False
    try:
        st = path.lstat()
    except OSError:
        return False
    if not stat.S_ISREG(st.st_mode):
        return False
    if partial:
        return not any(path.is_relative_to(k) for k in keep) and not process_alive(int(partial[1]))
    return now - st.st_mtime > TMP_STALE_S


__all__ = [
    "NAME_RE",
    "OutsideWorkspaceError",
    "Workspace",
    "WorkspaceError",
    "default_workspace",
    "sample_data_dir",
    "user_data_dir",
    "valid_name",
    "web_dir",
]
