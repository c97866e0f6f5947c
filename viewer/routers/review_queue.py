"""Correct next: a run's moments ranked by two models' disagreement or a model's error, paged,
with the moments a person marked reviewed left out (`multinet.review_queue`)."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Response
from pydantic import BaseModel

from multinet.review_queue import QueueError, Rank, review_queue
from viewer.deps import LiveDep, RunDep
from viewer.routers.predictions import ERRORS, _json, _model_list, all_ready
from viewer.schemas import ScoresComputing
from viewer.store import OpenRun

router = APIRouter(prefix="/runs/{name}", tags=["review queue"])
MAX_PAGE = 200


class QueueEntryPublic(BaseModel):
    frame: int
    score: float  # what the queue is ranked by
    disagreement: float | None  # between the first two models; null with one model
    errors: dict[str, float | None]  # per model; null: no ground truth for this moment
    mode: str  # the moment's behavioral mode (effective labels)


class ReviewQueuePublic(BaseModel):
    status: str
    run: str
    by: str
    split: str
    models: list[str]
    labels_version: int
    total: int  # entries in the whole queue
    offset: int
    limit: int
    reviewed: int  # moments the queue would list but a person marked reviewed
    entries: list[QueueEntryPublic]


def reviewed_frames(entry: OpenRun) -> np.ndarray:
    """(N,) bool: the moments the run's labels sidecar marks reviewed."""
    return entry.label_state().labels.reviewed(len(entry.run))


@router.get(
    "/review-queue",
    response_model=ReviewQueuePublic,
    responses={202: {"model": ScoresComputing, "description": "still computing"}, **ERRORS},
)
def read_review_queue(
    entry: RunDep,
    live: LiveDep,
    models: Annotated[str, Query(max_length=1024, description="comma-separated model names; "
                                 "the first two are compared")],
    by: Annotated[Rank, Query(description="rank by the first two models' disagreement, or by "
                              "the first model's error")] = "disagreement",
    split: Annotated[Literal["train", "val", "all"], Query(description="moments ranked")] = "all",
    offset: Annotated[int, Query(ge=0, le=1_000_000)] = 0,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 20,
) -> Response:
    """The queue's page [offset, offset + limit): 202 with progress until every model's
    predictions of the run are ready (as /scores), then the ranked moments."""
    names = _model_list(models)
    results = all_ready(live, entry, names)
    if isinstance(results, Response):
        return results
    state = entry.label_state()
    try:
        queue = review_queue(results, by, split, reviewed_frames(entry))
    except QueueError as e:
        raise HTTPException(422, str(e)) from None
    names_of = entry.run.behavioral_names
    page = queue.entries[offset : offset + limit]
    return _json({
        "status": "ready", "run": entry.name, "by": by, "split": split, "models": names,
        "labels_version": state.labels.version, "total": len(queue.entries),
        "offset": offset, "limit": limit, "reviewed": queue.reviewed,
        "entries": [{"frame": e.frame, "score": e.score, "disagreement": e.disagreement,
                     "errors": e.errors, "mode": names_of[int(state.behavioral[e.frame])]}
                    for e in page],
    })


__all__ = ["router"]
