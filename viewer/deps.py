"""Dependencies of the API handlers, as `Annotated` aliases (`WorkspaceDep`, `RunDep`, ...).

Everything a handler needs comes from the `Services` the app was created with (held on
`app.state.services`), so tests can build an app on any workspace or override `get_settings`.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request

from multinet.runs import RunFormatError
from viewer.counterfactuals import LiveCounterfactuals
from viewer.jobs import JobManager
from viewer.live import LiveModels
from viewer.live_sessions import LiveSessions
from viewer.saliency_cache import SaliencyCache
from viewer.services import Services
from viewer.settings import Settings
from viewer.store import OpenRun, RunNotFound, RunStore
from viewer.viewers import ViewServices
from viewer.workspace import NAME_RE, Workspace


def get_services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]


def get_settings(services: ServicesDep) -> Settings:
    return services.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_workspace(services: ServicesDep) -> Workspace:
    return services.workspace


WorkspaceDep = Annotated[Workspace, Depends(get_workspace)]


def get_store(services: ServicesDep) -> RunStore:
    return services.store


StoreDep = Annotated[RunStore, Depends(get_store)]


def get_live(services: ServicesDep) -> LiveModels:
    return services.live


LiveDep = Annotated[LiveModels, Depends(get_live)]


def get_counterfactuals(services: ServicesDep) -> LiveCounterfactuals:
    return services.counterfactuals


CounterfactualsDep = Annotated[LiveCounterfactuals, Depends(get_counterfactuals)]


def get_jobs(services: ServicesDep) -> JobManager:
    return services.jobs


JobsDep = Annotated[JobManager, Depends(get_jobs)]


def get_views(services: ServicesDep) -> ViewServices:
    return services.views


ViewsDep = Annotated[ViewServices, Depends(get_views)]


def get_drives(services: ServicesDep) -> LiveSessions:
    return services.drives


DrivesDep = Annotated[LiveSessions, Depends(get_drives)]

def get_saliency(services: ServicesDep) -> SaliencyCache:
    return services.saliency


SaliencyDep = Annotated[SaliencyCache, Depends(get_saliency)]

RunName = Annotated[str, Path(description="a run name from GET /api/v1/runs", max_length=128)]


def open_run(store: RunStore, name: str) -> OpenRun:
    """The run, or 404 (unknown or invalid name) / 422 (a file that is not a readable run)."""
    if not NAME_RE.match(name):
        raise HTTPException(404, f"no run named {name!r} (run names are file stems under runs/)")
    try:
        return store.get(name)
    except RunNotFound as e:
        raise HTTPException(404, str(e)) from None
    except RunFormatError as e:
        raise HTTPException(422, f"run {name!r} cannot be read: {e}") from None


def get_run(name: RunName, store: StoreDep) -> OpenRun:
    return open_run(store, name)


RunDep = Annotated[OpenRun, Depends(get_run)]
