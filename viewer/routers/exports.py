"""Exports from the page: a run as .rrd, .mcap, a DonkeyCar tub or a LeRobot dataset, made by an
`export` job into the workspace's exports/ folder, listed and downloaded (a folder as a .zip)."""

from __future__ import annotations

import shutil
import tempfile
from datetime import datetime, timezone
from pathlib import Path as FsPath
from typing import Annotated

from fastapi import APIRouter, BackgroundTasks, HTTPException, Path
from fastapi.responses import FileResponse

from viewer.deps import JobsDep, LiveDep, StoreDep, WorkspaceDep, open_run
from viewer.live import ModelNotFound
from viewer.routers.jobs import job_public, submit
from viewer.schemas import ErrorPublic, ExportIn, ExportPublic, JobPublic
from viewer.workspace import Workspace, valid_name

router = APIRouter(prefix="/exports", tags=["exports"])
EXPORTS = "exports"
SUFFIX = {"rrd": ".rrd", "mcap": ".mcap", "donkeycar": ".tub", "lerobot": ".lerobot"}
SAFE_FILE_HEADERS = {"X-Content-Type-Options": "nosniff", "Content-Security-Policy": "sandbox"}


def _folder(workspace: Workspace) -> FsPath:
    return workspace.root / EXPORTS


def _out_name(workspace: Workspace, run: str, fmt: str) -> str:
    """exports/<run><suffix>; a folder format never replaces one: <run>-2.tub, ..."""
    stem = run.replace("/", "_")
    name, k = f"{stem}{SUFFIX[fmt]}", 2
    while fmt in ("donkeycar", "lerobot") and (_folder(workspace) / name).exists():
        name, k = f"{stem}-{k}{SUFFIX[fmt]}", k + 1
    return name


@router.post("", status_code=201, response_model=JobPublic, responses={
    404: {"model": ErrorPublic, "description": "unknown run or model"},
    422: {"model": ErrorPublic, "description": "the export command refused the params"}})
def create_export(body: ExportIn, workspace: WorkspaceDep, store: StoreDep, live: LiveDep,
                  jobs: JobsDep) -> JobPublic:
    """Export a run in a format to exports/ as a job; its result names the output."""
    open_run(store, body.run)
    for model in body.models:
        try:
            live.info(model)
        except ModelNotFound as e:
            raise HTTPException(404, str(e)) from None
    _folder(workspace).mkdir(exist_ok=True)
    params: dict = {"run": [body.format, body.run],
                    "out": f"{EXPORTS}/{_out_name(workspace, body.run, body.format)}"}
    if body.models:
        params["models"] = list(body.models)
    if body.codec:
        params["codec"] = body.codec
    return job_public(submit(jobs, "export", params))


def _size(path: FsPath) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


@router.get("", response_model=list[ExportPublic])
def read_exports(workspace: WorkspaceDep) -> list[ExportPublic]:
    """What exports/ holds: files and folders (not partial ones), newest first."""
    folder = _folder(workspace)
    if not folder.is_dir():
        return []
    out = []
    for p in folder.iterdir():
        if not valid_name(p.name) or p.is_symlink() or not workspace.inside(p):
            continue
        modified = datetime.fromtimestamp(p.stat().st_mtime, timezone.utc)
        out.append(ExportPublic(name=p.name, folder=p.is_dir(), size=_size(p),
                                modified=modified.isoformat(timespec="seconds")))
    return sorted(out, key=lambda e: e.modified, reverse=True)


@router.get("/{name}", response_class=FileResponse, responses={
    200: {"content": {"application/octet-stream": {}, "application/zip": {}}},
    404: {"model": ErrorPublic, "description": "no such export"}})
def read_export(name: Annotated[str, Path(max_length=160)], workspace: WorkspaceDep,
                background: BackgroundTasks) -> FileResponse:
    """Download an export: a file as it is, a folder (tub, dataset) as one .zip."""
    path = _folder(workspace) / name
    if not valid_name(name) or path.is_symlink() or not path.exists() or \
            not workspace.inside(path):
        raise HTTPException(404, f"no export named {name!r} in {EXPORTS}/")
    if path.is_file():
        return FileResponse(path, media_type="application/octet-stream", filename=name,
                            headers=SAFE_FILE_HEADERS)
    tmp = FsPath(tempfile.mkdtemp(prefix="multinet-export-"))
    archive = tmp / f"{name}.zip"
    _zip(path, archive)
    background.add_task(shutil.rmtree, tmp, ignore_errors=True)
    return FileResponse(archive, media_type="application/zip", filename=archive.name,
                        headers=SAFE_FILE_HEADERS)


def _zip(folder: FsPath, archive: FsPath) -> None:
    """The folder's regular files under its own name; links are left out, never followed.
    Stored, not deflated: JPEG frames and video do not shrink."""
    import os
    import zipfile

    with zipfile.ZipFile(archive, "w", zipfile.ZIP_STORED) as z:
        for top, _dirs, files in os.walk(folder):  # does not descend into linked folders
            for f in sorted(files):
                p = FsPath(top) / f
                if p.is_file() and not p.is_symlink():
                    z.write(p, FsPath(folder.name) / p.relative_to(folder))
