"""The long-lived parts of a server, made once per app and closed when it stops."""

from __future__ import annotations

from dataclasses import dataclass, field

from viewer.counterfactuals import LiveCounterfactuals
from viewer.health_reports import HealthReports
from viewer.jobs import JobManager
from viewer.live import LiveModels
from viewer.live_drive import LiveConfig
from viewer.live_sessions import LiveSessions
from viewer.run_list import RunList
from viewer.saliency_cache import SaliencyCache
from viewer.settings import Settings
from viewer.store import RunStore
from viewer.thumbnails import Thumbnails
from viewer.viewers import ViewServices
from viewer.workspace import Workspace


def _tolerance(settings: Settings):  # noqa: ANN202 - multinet.quantize is imported late
    from multinet.quantize import GateTolerance

    return GateTolerance(loss_rel=settings.int8_loss_rel, max_abs=settings.int8_max_abs)


@dataclass
class Services:
    settings: Settings
    workspace: Workspace
    store: RunStore
    live: LiveModels
    jobs: JobManager
    views: ViewServices
    drives: LiveSessions = field(init=False)  # the live drive, its views and who steers it
    health: HealthReports = field(init=False)  # the dataset health report, cached per run
    thumbnails: Thumbnails = field(default_factory=Thumbnails)  # the runs list's pictures
    run_list: RunList = field(init=False)  # the runs list's summaries, kept per file version
    counterfactuals: LiveCounterfactuals = field(init=False)  # every mode's predictions of runs
    drive_autostart: LiveConfig | None = None  # `multinet-view drive`: starts with the server
    saliency: SaliencyCache = field(init=False)  # moments' saliency maps, made on request

    def __post_init__(self) -> None:
        self.drives = LiveSessions(self)
        self.health = HealthReports(self.store)
        self.run_list = RunList(self.store)
        self.saliency = SaliencyCache(self.live)
        self.counterfactuals = LiveCounterfactuals(self.live)
        self.views.counterfactuals = self.counterfactuals  # the viewers draw them too

    @staticmethod
    def create(settings: Settings) -> Services:
        workspace = Workspace.open(settings.workspace)
        store = RunStore(workspace)
        live = LiveModels(workspace, store, batch=settings.predict_batch, device=settings.device,
                          int8=settings.int8, int8_tolerance=_tolerance(settings))
        jobs = JobManager(
            workspace,
            max_training=settings.max_training_jobs,
            max_export=settings.max_export_jobs,
            max_queued=settings.max_queued_jobs,
        )
        views = ViewServices(settings, store, live)
        return Services(settings, workspace, store, live, jobs, views)

    def start(self) -> None:
        self.run_list.warm()
        self.jobs.start()
        self.views.start()
        self.drives.recover()
        if self.drive_autostart is not None:
            self.drives.start(self.drive_autostart, claimable=True)

    def close(self) -> None:
        self.drives.close()  # a drive still running is ended and written first
        self.views.stop()
        self.jobs.stop()
        self.live.stop()
        self.counterfactuals.stop()
        self.store.close()
