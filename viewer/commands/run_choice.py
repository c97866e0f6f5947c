"""Which run file a command works on: a path to a .h5 file, or a run name in the workspace.

Shared by `export` and `curate`, so neither command module imports the other for it. A name is
looked up in the workspace's run listing, never joined onto a path.
"""

from __future__ import annotations

from pathlib import Path

from viewer.commands import CommandError


def workspace_of(run_file: Path, given: Path | None) -> Path | None:
    """The workspace given, else the folder above the `runs/` that holds the run, if any."""
    if given is not None:
        return given
    for parent in run_file.resolve().parents:
        if parent.name == "runs":
            return parent.parent
    return None


def run_file(run: str, workspace: Path | None) -> Path:
    """A run file path as given, or a run name looked up in the workspace's listing."""
    path = Path(run)
    if path.suffix == ".h5" or path.exists():
        if not path.is_file():
            raise CommandError(f"no such run file: {path}")
        return path
    if workspace is None:
        raise CommandError(f"no run file {run!r}; give a path to a .h5 file or --workspace DIR")
    from viewer.workspace import Workspace

    index = Workspace.open(workspace, create=False).run_index()
    if run not in index:
        known = ", ".join(sorted(index)[:10]) or "none"
        raise CommandError(f"no run named {run!r} in {workspace}/runs (runs: {known})")
    return index[run]
