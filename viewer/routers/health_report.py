"""The dataset health report (multinet/health.py): the workspace's, and one run's.

Not `/health`, which says whether the server is up. Plain `def` handlers: a first report reads
every run's signals, file work that must not hold the event loop.
"""

from __future__ import annotations

from dataclasses import asdict

from fastapi import APIRouter, HTTPException

from multinet.health import finding_counts, mode_totals, thresholds
from viewer.deps import RunName, ServicesDep
from viewer.routers.runs import NOT_FOUND, UNREADABLE
from viewer.schemas import HealthReportPublic, RunHealthPublic
from viewer.store import RunNotFound
from viewer.workspace import NAME_RE

router = APIRouter(prefix="/health-report", tags=["health report"])


@router.get("", response_model=HealthReportPublic)
def read_health_report(services: ServicesDep) -> HealthReportPublic:
    """Every run's time, usable moments, corrections and findings; totals per behavioral mode.

    Each run is judged against the others' speed profiles; cached per run and labels digest.
    """
    reports, bad = services.health.report()
    return HealthReportPublic(
        runs=[RunHealthPublic(**r.to_json()) for r in reports],
        modes=[asdict(m) for m in mode_totals(reports)],
        counts=dict(finding_counts(reports)),
        unreadable=[asdict(b) for b in bad],
        thresholds=thresholds(),
    )


@router.get("/{name}", response_model=RunHealthPublic, responses={**NOT_FOUND, **UNREADABLE})
def read_run_health(name: RunName, services: ServicesDep) -> RunHealthPublic:
    """One run's report (its speed still judged against the other runs)."""
    if not NAME_RE.match(name):
        raise HTTPException(404, f"no run named {name!r} (run names are file stems under runs/)")
    try:
        reports, bad = services.health.report(only=name)
    except RunNotFound as e:
        raise HTTPException(404, str(e)) from None
    if not reports:
        reason = bad[0].error if bad else "it could not be read"
        raise HTTPException(422, f"run {name!r} has no health report: {reason}")
    return RunHealthPublic(**reports[0].to_json())
