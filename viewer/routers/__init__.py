"""One router per resource of the API; `viewer.app` mounts them all under /api/v1."""

from viewer.routers import (
    counterfactual,
    drive,
    exports,
    health,
    health_report,
    imports,
    jobs,
    labels,
    models,
    predictions,
    recordings,
    results,
    review_queue,
    runs,
    saliency,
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
    counterfactual.router,
    counterfactual.model_router,
    jobs.router,
    recordings.router,
    exports.router,
    imports.router,
    results.router,
    views.router,
    drive.router,
    saliency.router,
    review_queue.router,
)

__all__ = ["ROUTERS"]
