"""Models: the trained checkpoints in the workspace, with their metadata."""

from __future__ import annotations

import functools
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path

from viewer.deps import LiveDep, StoreDep
from viewer.live import ModelNotFound
from viewer.model_colours import model_colours
from viewer.model_provenance import staleness
from viewer.palette import public
from viewer.schemas import ErrorPublic, ModelPublic, PalettePublic
from viewer.workspace import sample_data_dir

router = APIRouter(prefix="/models", tags=["models"])
palette_router = APIRouter(prefix="/palette", tags=["palette"])
MODEL_NOT_FOUND = {404: {"model": ErrorPublic, "description": "unknown model"}}


def model_public(info: Any, color: str | None = None, engine: Any = None,
                 stale: tuple[bool | None, list[str]] = (None, [])) -> ModelPublic:
    """A model as the API shows it; an unreadable checkpoint keeps its name and its error.

    `engine`: which path predicts it (viewer.int8_gate); `stale` is
    viewer.model_provenance.staleness: have its runs' labels changed since training?
    """
    meta = dict(info.meta)
    provenance = meta.get("provenance")
    epoch = meta.get("epoch")
    metrics = meta.get("metrics")
    return ModelPublic(
        name=info.name,
        kind=str(info.kind),
        modes=list(info.modes),
        epoch=int(epoch) if isinstance(epoch, (int, float)) else None,
        metrics=metrics if isinstance(metrics, dict) else {},
        meta={k: v for k, v in meta.items() if k not in ("metrics", "provenance")},
        error=info.error,
        color=color,
        engine=None if engine is None else engine.public(),
        provenance=provenance if isinstance(provenance, dict) else None,
        labels_changed=stale[0],
        changed_runs=stale[1],
        shipped=info.name in shipped_models(),
    )


@functools.cache
def shipped_models() -> frozenset[str]:
    """The sample models shipped with the code (sample_data/models, the default workspace's):
    the page compares these by default rather than whichever MultiNet sorts first."""
    from multinet.checkpoints import list_models

    folder = sample_data_dir() / "models"
    return frozenset(info.name for info in list_models(folder)) if folder.is_dir() else frozenset()


@router.get("", response_model=list[ModelPublic])
def read_models(live: LiveDep, store: StoreDep) -> list[ModelPublic]:
    """Every model in models/ (an MTL group of per-mode networks is one model), each with its
    colour and whether its runs' labels changed since it was trained; a checkpoint that cannot
    be read is listed with its `error`."""
    infos = live.models()
    colors = model_colours(live.workspace.models, (info.name for info in infos))
    names = store.names()
    return [model_public(info, colors[info.name], live.engine(info),
                         staleness(store, info.meta, names)) for info in infos]


@router.get("/{model}", response_model=ModelPublic, responses=MODEL_NOT_FOUND)
def read_model(model: Annotated[str, Path(max_length=128)], live: LiveDep,
               store: StoreDep) -> ModelPublic:
    """One model's kind, modes, epoch, metrics, metadata and provenance: the runs, label
    versions and labels digest it trained on, and whether they changed since."""
    infos = {info.name: info for info in live.models()}
    if model not in infos:
        raise HTTPException(404, str(ModelNotFound(model)))
    info = infos[model]
    return model_public(info, model_colours(live.workspace.models, infos)[model], live.engine(info),
                        staleness(store, info.meta, store.names()))


@palette_router.get("", response_model=PalettePublic)
def read_palette() -> PalettePublic:
    """The one palette: ground truth, the model colours (each model keeps the one it got when
    the workspace first saw it: viewer.model_colours), behavioral and operation modes; Rerun
    and viser draw with the same colours."""
    return PalettePublic(**public())
