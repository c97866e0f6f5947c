"""Jobs: start sample / train / experiment / evaluate / export, follow them, read logs, cancel."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Request
from fastapi.responses import PlainTextResponse, StreamingResponse

from viewer.deps import JobsDep
from viewer.job_args import JobParamsError, epoch_rules
from viewer.jobs import FINAL, Job, JobFinished, JobManager, JobNotFound
from viewer.schemas import ErrorPublic, JobIn, JobPublic, JobRulesPublic

router = APIRouter(prefix="/jobs", tags=["jobs"])
JobId = Annotated[str, Path(min_length=1, max_length=64)]
JOB_NOT_FOUND = {404: {"model": ErrorPublic, "description": "unknown job"}}
KEEPALIVE_S = 15.0
POLL_S = 0.1


def job_public(job: Job) -> JobPublic:
    return JobPublic(**job.public())


def _job(jobs: JobManager, job_id: str) -> Job:
    try:
        return jobs.get(job_id)
    except JobNotFound as e:
        raise HTTPException(404, str(e)) from None


@router.post(
    "",
    status_code=201,
    response_model=JobPublic,
    responses={
        422: {"model": ErrorPublic, "description": "unknown kind or bad params"},
        429: {"model": ErrorPublic, "description": "the queue holds its limit of waiting jobs"},
    },
)
def create_job(job: JobIn, jobs: JobsDep) -> JobPublic:
    """Queue a command as a job; params are its options (see `multinet-view KIND --help`)."""
    return job_public(submit(jobs, job.kind, dict(job.params)))


def submit(jobs: JobManager, kind: str, params: dict) -> Job:
    try:
        return jobs.submit(kind, params)
    except JobParamsError as e:
        raise HTTPException(422, f"{kind}: {e}") from None
    # a full queue is 429 through the app's one mapping of errors (viewer/app.py ERROR_STATUS)


@router.get("/rules", response_model=JobRulesPublic)
def read_job_rules() -> JobRulesPublic:
    """The rules a job's params must keep that span fields: `moments_per_epoch` at least the
    batch size (the trainer's `check_epoch_size`), with each kind's default batch size."""
    return JobRulesPublic(batch_size_default=epoch_rules())


@router.get("", response_model=list[JobPublic])
def read_jobs(jobs: JobsDep) -> list[JobPublic]:
    """All jobs, newest first (including those of earlier servers on this workspace)."""
    return [job_public(j) for j in jobs.list()]


@router.get("/{job_id}", response_model=JobPublic, responses=JOB_NOT_FOUND)
def read_job(job_id: JobId, jobs: JobsDep) -> JobPublic:
    return job_public(_job(jobs, job_id))


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={
        200: {"content": {"text/event-stream": {}}, "description": "Job JSON per change"},
        **JOB_NOT_FOUND,
    },
)
async def read_job_events(job_id: JobId, jobs: JobsDep, request: Request) -> StreamingResponse:
    """Server-Sent Events: the job as JSON whenever it changes; ends with `event: end`."""
    _job(jobs, job_id)
    return StreamingResponse(
        _events(jobs, job_id, request),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


async def _events(jobs: JobManager, job_id: str, request: Request) -> AsyncIterator[str]:
    seen, quiet = -1, 0.0
    while True:
        job = jobs.get(job_id)
        if job.revision != seen:
            seen, quiet = job.revision, 0.0
            final = job.state in FINAL
            data = json.dumps(job.public(), default=str)
            yield f"event: {'end' if final else 'progress'}\ndata: {data}\n\n"
            if final:
                return
        elif quiet >= KEEPALIVE_S:
            quiet = 0.0
            yield ": keepalive\n\n"
        if await request.is_disconnected():
            return
        await asyncio.sleep(POLL_S)
        quiet += POLL_S


@router.get(
    "/{job_id}/log",
    response_model=None,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}, **JOB_NOT_FOUND},
)
def read_job_log(job_id: JobId, jobs: JobsDep) -> PlainTextResponse:
    """The job's output so far (its command's stdout and stderr)."""
    try:
        return PlainTextResponse(jobs.log(job_id))
    except JobNotFound as e:
        raise HTTPException(404, str(e)) from None


@router.post(
    "/{job_id}/cancel",
    response_model=JobPublic,
    responses={**JOB_NOT_FOUND, 409: {"model": ErrorPublic, "description": "already finished"}},
)
def cancel_job(job_id: JobId, jobs: JobsDep) -> JobPublic:
    """Stop a job: a queued one never starts, a running one's process group is terminated."""
    try:
        return job_public(jobs.cancel(job_id))
    except JobNotFound as e:
        raise HTTPException(404, str(e)) from None
    except JobFinished as e:
        raise HTTPException(409, str(e)) from None
