"""Views: where the embedded Rerun and viser viewers are, and what they show."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from viewer.deps import LiveDep, StoreDep, ViewsDep, open_run
from viewer.live import ModelNotFound
from viewer.schemas import ErrorPublic, ViewSelectIn, ViewsPublic
from viewer.viewers import Selection

router = APIRouter(prefix="/views", tags=["views"])


@router.get("", response_model=ViewsPublic)
def read_views(views: ViewsDep) -> ViewsPublic:
    """The viewers' URLs (for iframes), whether each is running, and the current selection."""
    return ViewsPublic(**views.public())


@router.post(
    "/select",
    response_model=ViewsPublic,
    responses={404: {"model": ErrorPublic, "description": "unknown run, frame or model"}},
)
def select_view(body: ViewSelectIn, views: ViewsDep, store: StoreDep, live: LiveDep) -> ViewsPublic:
    """Show this run, frame and models in Rerun and viser (applied in the background)."""
    entry = open_run(store, body.run)
    if body.frame >= len(entry.run):
        raise HTTPException(
            404, f"frame {body.frame} out of range: run {body.run!r} has {len(entry.run)} frames"
        )
    for model in body.models:
        try:
            live.info(model)
        except ModelNotFound as e:
            raise HTTPException(404, str(e)) from None
    views.select(Selection(body.run, body.frame, tuple(dict.fromkeys(body.models)),
                           body.counterfactual))
    return ViewsPublic(**views.public())
