"""Recordings: Rerun .rrd files in the workspace, exported from runs, downloadable."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path
from fastapi.responses import FileResponse

from viewer.deps import JobsDep, LiveDep, StoreDep, WorkspaceDep, open_run
from viewer.live import ModelNotFound
from viewer.routers.jobs import job_public, submit
from viewer.schemas import ErrorPublic, JobPublic, RecordingIn, RecordingPublic
from viewer.workspace import OutsideWorkspaceError

router = APIRouter(prefix="/recordings", tags=["recordings"])
RRD = ".rrd"
SAFE_FILE_HEADERS = {"X-Content-Type-Options": "nosniff", "Content-Security-Policy": "sandbox"}


@router.get("", response_model=list[RecordingPublic])
def read_recordings(workspace: WorkspaceDep) -> list[RecordingPublic]:
    """The .rrd files in recordings/, with size and time."""
    out = []
    for p in workspace.listing(workspace.recordings, (RRD,)):
        st = p.stat()
        modified = datetime.fromtimestamp(st.st_mtime, timezone.utc).isoformat(timespec="seconds")
        out.append(RecordingPublic(name=p.name, size=st.st_size, modified=modified))
    return out


@router.post(
    "",
    status_code=201,
    response_model=JobPublic,
    responses={
        404: {"model": ErrorPublic, "description": "unknown run or model"},
        422: {"model": ErrorPublic, "description": "the export command refused the params"},
    },
)
def create_recording(
    body: RecordingIn, workspace: WorkspaceDep, store: StoreDep, live: LiveDep, jobs: JobsDep
) -> JobPublic:
    """Export a run (with these models' predictions) to recordings/<run>.rrd as a job."""
    open_run(store, body.run)  # 404 for an unknown run before a job starts
    for model in [*body.models, *([body.saliency] if body.saliency else [])]:
        try:
            live.info(model)
        except ModelNotFound as e:
            raise HTTPException(404, str(e)) from None
    # export finds runs by name, and writes recordings/<run>.rrd; the format is named, so a run
    # called like a format (`mcap`) is still the run
    params: dict = {"run": ["rrd", body.run]}
    if body.models:
        params["models"] = list(body.models)
    if body.saliency:
        params["saliency"] = body.saliency
    return job_public(submit(jobs, "export", params))


@router.get(
    "/{file}",
    response_class=FileResponse,
    responses={
        200: {"content": {"application/octet-stream": {}}},
        404: {"model": ErrorPublic, "description": "unknown recording"},
    },
)
def read_recording(
    file: Annotated[str, Path(max_length=140)], workspace: WorkspaceDep
) -> FileResponse:
    """Download one .rrd file (open it with `rerun FILE`)."""
    if not file.endswith(RRD):
        raise HTTPException(404, f"no recording {file!r}: recordings are .rrd files")
    try:
        path = workspace.file_in(workspace.recordings, file)
    except (OutsideWorkspaceError, FileNotFoundError):
        raise HTTPException(404, f"no recording named {file!r} in recordings/") from None
    return FileResponse(
        path, media_type="application/octet-stream", filename=file, headers=SAFE_FILE_HEADERS
    )
