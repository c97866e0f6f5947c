"""Predictions: a model's 10 steer and 10 motor values for a moment or a whole run, and the paths
they trace (ground truth beside each model) for the page to draw over the camera frames."""

from __future__ import annotations

import json
from typing import Annotated

import numpy as np
from fastapi import APIRouter, HTTPException, Path, Query, Response

from viewer.deps import LiveDep, RunDep
from viewer.live import LiveModels, ModelError, ModelNotFound, Ready
from viewer.routers.runs import NOT_FOUND
from viewer.schemas import (
    MAX_FRAME,
    ErrorPublic,
    MomentPredictionPublic,
    PathPublic,
    PredictionsComputing,
    PredictionsPublic,
    TrajectoriesPublic,
)
from viewer.store import OpenRun

router = APIRouter(prefix="/runs/{name}", tags=["predictions"])
ModelName = Annotated[str, Query(min_length=1, max_length=128, description="a model name")]
Frame = Annotated[int, Path(ge=-MAX_FRAME, le=MAX_FRAME)]
ERRORS = {
    **NOT_FOUND,
    422: {"model": ErrorPublic, "description": "the model cannot predict (reason given)"},
}


def _model_errors(fn, *args):
    try:
        return fn(*args)
    except ModelNotFound as e:
        raise HTTPException(404, str(e)) from None
    except ModelError as e:
        raise HTTPException(422, str(e)) from None


def _check_frame(entry: OpenRun, frame: int) -> int:
    n = len(entry.run)
    if not 0 <= frame < n:
        raise HTTPException(
            404, f"frame {frame} out of range: run {entry.name!r} has frames 0..{n - 1}"
        )
    return frame


@router.get(
    "/predictions",
    response_model=PredictionsPublic,
    responses={202: {"model": PredictionsComputing, "description": "still computing"}, **ERRORS},
)
def read_predictions(entry: RunDep, model: ModelName, live: LiveDep) -> Response:
    """The model's predictions for every frame: 202 with progress until ready, then 200."""
    result = _model_errors(live.run_predictions, model, entry)
    if not isinstance(result, Ready):
        if result.error is not None:
            raise HTTPException(422, result.error)
        body = PredictionsComputing(
            status="computing", progress=result.progress, model=model, run=entry.name
        )
        return Response(body.model_dump_json(), status_code=202, media_type="application/json")
    values = np.round(result.values.astype(np.float64), 6)  # (N, 20); 6 digits: float32 noise
    body = {
        "status": "ready",
        "model": model,
        "run": entry.name,
        "labels_version": entry.label_state().labels.version,
        "frames": len(values),
        "values": values.tolist(),
    }
    # built by hand: validating 200,000 floats through pydantic costs more than computing them
    return Response(json.dumps(body, separators=(",", ":")), media_type="application/json")


@router.get("/predictions/{frame}", response_model=MomentPredictionPublic, responses=ERRORS)
def read_moment_prediction(
    entry: RunDep, frame: Frame, model: ModelName, live: LiveDep
) -> MomentPredictionPublic:
    """One moment's 10 steer and 10 motor values (from the cache, or computed now)."""
    _check_frame(entry, frame)
    pred = _model_errors(live.moment, model, entry, frame)
    names = entry.run.behavioral_names
    mode = int(entry.label_state().behavioral[frame])
    return MomentPredictionPublic(
        model=model,
        frame=frame,
        mode=names[mode] if mode < len(names) else str(mode),
        steer=[float(v) for v in pred[:10]],
        motor=[float(v) for v in pred[10:]],
    )


def _path(steer: np.ndarray, motor: np.ndarray, geometry) -> PathPublic:
    from viewer.paths import image_strips, predict_paths

    ground = predict_paths(steer[None], motor[None], car=geometry.car, dt=geometry.dt)  # (1, 11, 2)
    uv, ok = image_strips(ground, geometry.camera, "left")  # (1, 11, 2), (1, 11)
    return PathPublic(
        steer=[float(v) for v in steer],
        motor=[float(v) for v in motor],
        path=[(float(x), float(y)) for x, y in ground[0]],
        pixels=[
            (float(u), float(v)) if good else None
            for (u, v), good in zip(uv[0], ok[0], strict=True)
        ],
    )


@router.get("/trajectories/{frame}", response_model=TrajectoriesPublic, responses=ERRORS)
def read_trajectories(
    entry: RunDep,
    frame: Frame,
    live: LiveDep,
    models: Annotated[str, Query(max_length=1024, description="comma-separated model names")] = "",
) -> TrajectoriesPublic:
    """Ground-truth and predicted 10-step paths: car frame (m) and left-camera pixels."""
    from multinet.trajectory import ParamsError
    from viewer.paths import future_controls, run_geometry

    _check_frame(entry, frame)
    run = entry.run
    try:
        geometry = run_geometry(run)
    except ParamsError as e:
        raise HTTPException(422, str(e)) from None
    steer, motor = future_controls(
        run.steer[frame : frame + 10], run.motor[frame : frame + 10]
    )  # (k, 10)
    out = TrajectoriesPublic(
        frame=frame, dt=geometry.dt, ground_truth=_path(steer[0], motor[0], geometry), models={}
    )
    for model in _model_list(models):
        pred = _model_errors(live.moment, model, entry, frame)  # (20,)
        out.models[model] = _path(pred[:10], pred[10:], geometry)
    return out


def _model_list(models: str) -> list[str]:
    names = [m.strip() for m in models.split(",") if m.strip()]
    if len(names) > 8:
        raise HTTPException(422, f"at most 8 models at once, got {len(names)}")
    return list(dict.fromkeys(names))


__all__ = ["LiveModels", "router"]
