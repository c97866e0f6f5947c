"""Results: the files experiments and evaluations leave under results/<name>/."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path
from fastapi.responses import FileResponse

from viewer.deps import WorkspaceDep
from viewer.routers.recordings import SAFE_FILE_HEADERS
from viewer.schemas import ErrorPublic, ResultFilePublic, ResultPublic
from viewer.workspace import OutsideWorkspaceError, valid_name

router = APIRouter(prefix="/results", tags=["results"])
MEDIA_TYPES = {
    ".json": "application/json",
    ".csv": "text/csv",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".txt": "text/plain",
    ".md": "text/markdown",
    ".log": "text/plain",
}
Name = Annotated[str, Path(max_length=128)]


def media_type(name: str) -> str:
    dot = name.rfind(".")
    return MEDIA_TYPES.get(name[dot:].lower() if dot >= 0 else "", "application/octet-stream")


@router.get("", response_model=list[ResultPublic])
def read_results(workspace: WorkspaceDep) -> list[ResultPublic]:
    """Each folder in results/ with its files."""
    out = []
    root = workspace.results
    folders = sorted(
        p for p in root.iterdir() if p.is_dir() and valid_name(p.name) and workspace.inside(p)
    )
    for folder in folders:
        files = [
            ResultFilePublic(name=p.name, size=p.stat().st_size, type=media_type(p.name))
            for p in workspace.listing(folder)
        ]
        out.append(ResultPublic(name=folder.name, files=files))
    return out


@router.get(
    "/{name}/{file}",
    responses={
        200: {"content": {"application/json": {}, "text/csv": {}, "image/png": {}}},
        404: {"model": ErrorPublic, "description": "unknown result or file"},
    },
)
def read_result_file(name: Name, file: Name, workspace: WorkspaceDep) -> FileResponse:
    """One result file, typed by its extension."""
    folder = workspace.results / name
    try:
        if not valid_name(name) or not folder.is_dir():
            raise FileNotFoundError(name)
        path = workspace.file_in(folder, file)
    except (OutsideWorkspaceError, FileNotFoundError):
        raise HTTPException(404, f"no result file {name}/{file} in results/") from None
    return FileResponse(path, media_type=media_type(file), headers=SAFE_FILE_HEADERS)
