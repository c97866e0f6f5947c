"""The long-lived parts of a server, made once per app and closed when it stops."""

from __future__ import annotations

from dataclasses import dataclass

from viewer.jobs import JobManager
from viewer.live import LiveModels
from viewer.settings import Settings
from viewer.store import RunStore
from viewer.viewers import ViewServices
from viewer.workspace import Workspace


@dataclass
class Services:
    settings: Settings
    workspace: Workspace
    store: RunStore
    live: LiveModels
    jobs: JobManager
    views: ViewServices

    @staticmethod
    def create(settings: Settings) -> Services:
        workspace = Workspace.open(settings.workspace)
        store = RunStore(workspace)
        live = LiveModels(workspace, store, batch=settings.predict_batch, device=settings.device)
        jobs = JobManager(
            workspace,
            max_training=settings.max_training_jobs,
            max_export=settings.max_export_jobs,
            max_queued=settings.max_queued_jobs,
        )
        views = ViewServices(settings, store, live)
        return Services(settings, workspace, store, live, jobs, views)

    def start(self) -> None:
        self.jobs.start()
        self.views.start()

    def close(self) -> None:
        self.views.stop()
        self.jobs.stop()
        self.live.stop()
        self.store.close()
