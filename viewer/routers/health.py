"""Health: is the server up, and what is it serving."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from fastapi import APIRouter

from viewer.deps import ServicesDep
from viewer.schemas import HealthPublic

router = APIRouter(prefix="/health", tags=["health"])


def _version() -> str:
    try:
        return version("multinet-view")
    except PackageNotFoundError:
        return "0+unknown"


@router.get("", response_model=HealthPublic)
def read_health(services: ServicesDep) -> HealthPublic:
    """`ok`, the version, the workspace folder, how many runs and running jobs."""
    return HealthPublic(
        status="ok",
        version=_version(),
        workspace=str(services.workspace.root),
        runs=len(services.store.names()),
        jobs_running=services.jobs.running_count(),
    )
