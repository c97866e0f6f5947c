"""One router per resource of the API; `viewer.app` mounts them all under /api/v1."""

from viewer.routers import (
    drive,
    health,
    health_report,
    jobs,
    labels,
    models,
    predictions,
    recordings,
    results,
    runs,
    views,
)

ROUTERS = (
    health.router,
    health_report.router,
    runs.router,
    labels.router,
    models.router,
    models.palette_router,
    predictions.router,
    jobs.router,
    recordings.router,
    results.router,
    views.router,
    drive.router,
)

__all__ = ["ROUTERS"]
