"""Models: the trained checkpoints in the workspace, with their metadata."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path

from viewer.deps import LiveDep
from viewer.live import ModelNotFound
from viewer.schemas import ErrorPublic, ModelPublic

router = APIRouter(prefix="/models", tags=["models"])
MODEL_NOT_FOUND = {404: {"model": ErrorPublic, "description": "unknown model"}}


def model_public(info: Any) -> ModelPublic:
    meta = dict(info.meta)
    epoch = meta.get("epoch")
    metrics = meta.get("metrics")
    return ModelPublic(
        name=info.name,
        kind=str(info.kind),
        modes=list(info.modes),
        epoch=int(epoch) if isinstance(epoch, (int, float)) else None,
        metrics=metrics if isinstance(metrics, dict) else {},
        meta={k: v for k, v in meta.items() if k not in ("metrics",)},
    )


@router.get("", response_model=list[ModelPublic])
def read_models(live: LiveDep) -> list[ModelPublic]:
    """Every model in models/ (an MTL group of per-mode networks is one model)."""
    return [model_public(info) for info in live.models()]


@router.get("/{model}", response_model=ModelPublic, responses=MODEL_NOT_FOUND)
def read_model(model: Annotated[str, Path(max_length=128)], live: LiveDep) -> ModelPublic:
    """One model's kind, modes, epoch, metrics and metadata."""
    try:
        return model_public(live.info(model))
    except ModelNotFound as e:
        raise HTTPException(404, str(e)) from None
