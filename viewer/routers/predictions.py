"""Predictions: a model's 10 steer and 10 motor values for a moment or a whole run, and the paths
they trace (ground truth beside each model) for the page to draw over the camera frames."""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Path, Query, Response

from multinet.predict import aligned_frames, frame_split, offsets, run_scores
from viewer.deps import LiveDep, RunDep
from viewer.live import Failed, LiveModels, ModelError, ModelNotFound, Pending, Ready
from viewer.model_colours import model_colours
from viewer.palette import FALLBACK
from viewer.routers.runs import NOT_FOUND
from viewer.schemas import (
    MAX_FRAME,
    ErrorPublic,
    MomentPredictionPublic,
    PathPublic,
    PredictionsComputing,
    PredictionsPublic,
    PredictionWindowPublic,
    ScoresComputing,
    ScoresPublic,
    TrajectoriesPublic,
)
from viewer.store import OpenRun

router = APIRouter(prefix="/runs/{name}", tags=["predictions"])
ModelName = Annotated[str, Query(min_length=1, max_length=128, description="a model name")]
Frame = Annotated[int, Path(ge=-MAX_FRAME, le=MAX_FRAME)]
WindowFrame = Annotated[int | None, Query(ge=-MAX_FRAME, le=MAX_FRAME,
                                          description="a window of frames, predicted first")]
ERRORS = {
    **NOT_FOUND,
    422: {"model": ErrorPublic, "description": "the model cannot predict (reason given)"},
}


def model_errors(fn, *args):  # noqa: ANN001, ANN002, ANN201
    """`fn(*args)` with the live model's errors as HTTP: unknown model 404, cannot predict 422."""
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


def _numbers(values: np.ndarray) -> list:
    """Floats rounded to 6 digits (float32 noise); NaN and infinities (a diverged model) as
    null, since JSON has no such numbers. Any shape: (N,) or (N, 20) alike."""
    rounded = np.round(np.asarray(values, dtype=np.float64), 6)
    if np.isfinite(rounded).all():
        return rounded.tolist()
    return np.where(np.isfinite(rounded), rounded, None).tolist()


def _significant(values: np.ndarray, digits: int = 6) -> list[float | None]:
    """Floats to `digits` significant digits, non-finite as null: a disagreement of 3e-5 keeps
    its precision, which `_numbers`' 6 decimals would not, and the answer stays small."""
    return [float(f"{v:.{digits}g}") if math.isfinite(v) else None
            for v in np.asarray(values, dtype=np.float64).tolist()]


def _json(body: dict, status: int = 200) -> Response:
    """Built by hand: validating 200,000 floats through pydantic costs more than computing them."""
    return Response(json.dumps(body, separators=(",", ":")), status_code=status,
                    media_type="application/json")


@router.get(
    "/predictions",
    response_model=PredictionsPublic,
    responses={
        202: {"model": PredictionsComputing, "description": "still computing"},
        500: {"model": ErrorPublic, "description": "the prediction failed (the reason)"},
        **ERRORS,
    },
)
def read_predictions(
    entry: RunDep,
    model: ModelName,
    live: LiveDep,
    start: WindowFrame = None,
    stop: WindowFrame = None,
) -> Response:
    """The model's predictions for every frame, aligned and scored: 202 with progress, then 200.

    `offsets[k]` says which frame prediction k of a moment belongs to; `error` and `split` are
    the per-moment validation error and split that `multinet-view evaluate` uses. With a window
    (`start`, `stop`: frames start..stop-1, around the playhead) the server predicts those
    frames first, and each 202 carries the window's values done so far.
    """
    window = _window(entry, start, stop)
    focus = None if window is None else (window[0] + window[1]) // 2
    result = model_errors(live.run_predictions, model, entry, focus)
    if isinstance(result, Failed):
        raise HTTPException(result.status, result.reason)
    if isinstance(result, Pending):
        body = PredictionsComputing(
            status="computing", progress=result.progress, model=model, run=entry.name,
            window=None if window is None else _window_body(result, window,
                                                           model_errors(live.stride, model)),
        )
        return Response(body.model_dump_json(), status_code=202, media_type="application/json")
    values = result.values  # (N, 20)
    return _json({
        "status": "ready",
        "model": model,
        "run": entry.name,
        "labels_version": entry.label_state().labels.version,
        "frames": len(values),
        "values": _numbers(values),
        "stride": result.stride,
        "offsets": offsets(result.stride).tolist(),
        "error": _numbers(result.error),
        "split": frame_split(len(values), result.moments),
    })


def _window(entry: OpenRun, start: int | None, stop: int | None) -> tuple[int, int] | None:
    """The window asked for, clipped to the run; None when none was asked for."""
    if start is None and stop is None:
        return None
    n = len(entry.run)
    a = 0 if start is None else max(0, start)
    b = n if stop is None else min(n, stop)
    if b <= a:
        raise HTTPException(422, f"the window start={start}, stop={stop} holds no frame of run "
                            f"{entry.name!r} (frames 0..{n - 1}); give start < stop")
    return a, b


def _window_body(pending: Pending, window: tuple[int, int], stride: int) -> PredictionWindowPublic:
    values, done = pending.window(*window)  # (k, 20), (k,)
    rows = _numbers(values)
    return PredictionWindowPublic(
        start=window[0], stop=window[1], values=[r if d else None for r, d in zip(rows, done,
                                                                                  strict=True)],
        stride=stride, offsets=offsets(stride).tolist())


@router.get("/predictions/{frame}", response_model=MomentPredictionPublic, responses=ERRORS)
def read_moment_prediction(
    entry: RunDep, frame: Frame, model: ModelName, live: LiveDep
) -> MomentPredictionPublic:
    """One moment's 10 steer and 10 motor values (from the cache, or computed now)."""
    _check_frame(entry, frame)
    pred = model_errors(live.moment, model, entry, frame)
    stride = model_errors(live.stride, model)
    names = entry.run.behavioral_names
    mode = int(entry.label_state().behavioral[frame])
    return MomentPredictionPublic(
        model=model,
        frame=frame,
        mode=names[mode] if mode < len(names) else str(mode),
        steer=[float(v) for v in pred[:10]],
        motor=[float(v) for v in pred[10:]],
        frames=aligned_frames(frame, stride).tolist(),
    )


@router.get(
    "/scores",
    response_model=ScoresPublic,
    responses={202: {"model": ScoresComputing, "description": "still computing"}, **ERRORS},
)
def read_scores(
    entry: RunDep,
    live: LiveDep,
    models: Annotated[str, Query(max_length=1024, description="comma-separated model names")],
    split: Annotated[Literal["train", "val", "all"], Query(description="moments scored")] = "val",
) -> Response:
    """Per-mode losses of each model on the run's split, exactly as `multinet-view evaluate`.

    202 with each model's progress until all are ready; then the losses, each model's worst
    moments, ΔLoss% (one MultiNet and one MTL model) and where the first two disagree most.
    """
    names = _model_list(models)
    results = all_ready(live, entry, names)
    if isinstance(results, Response):
        return results
    kinds = {m: model_errors(live.info, m).kind for m in names}
    colors = model_colours(live.workspace.models, (info.name for info in live.models()))
    body = run_scores(results, kinds, entry.run.behavioral_names, split)
    for name, score in body["models"].items():
        score["color"] = colors.get(name, FALLBACK)
    if body["disagreement"] is not None:  # (N,) -> JSON: small numbers keep their digits
        body["disagreement"]["values"] = _significant(body["disagreement"]["values"])
    return _json({"status": "ready", "run": entry.name, "split": split,
                  "labels_version": entry.label_state().labels.version, **body})


def all_ready(live: LiveModels, entry: OpenRun, names: list[str]) -> dict[str, Ready] | Response:
    """Every named model's predictions of the run, or the 202 with each one's progress while
    some still compute; a model that failed is its status with its reason."""
    if not names:
        raise HTTPException(422, "models: name at least one model")
    results = {m: model_errors(live.run_predictions, m, entry) for m in names}
    for m, r in results.items():
        if isinstance(r, Failed):
            raise HTTPException(r.status, f"{m}: {r.reason}")
    if any(isinstance(r, Pending) for r in results.values()):
        progress = {m: 1.0 if isinstance(r, Ready) else r.progress for m, r in results.items()}
        body = ScoresComputing(status="computing", progress=progress, run=entry.name)
        return Response(body.model_dump_json(), status_code=202, media_type="application/json")
    return results


def _path(steer: np.ndarray, motor: np.ndarray, geometry, scale: float = 1.0) -> PathPublic:
    """One moment's 10 steps as a path (metres) and its pixels, drawn `scale` times as long."""
    from multinet.trajectory import image_strips

    ground = _ground(steer, motor, geometry)  # (1, 11, 2)
    uv, ok = image_strips(ground * scale, geometry.camera, "left")  # (1, 11, 2), (1, 11)
    return PathPublic(
        steer=[float(v) for v in steer],
        motor=[float(v) for v in motor],
        path=[(float(x), float(y)) for x, y in ground[0]],
        pixels=[
            (float(u), float(v)) if good else None
            for (u, v), good in zip(uv[0], ok[0], strict=True)
        ],
    )


def _ground(steer: np.ndarray, motor: np.ndarray, geometry) -> np.ndarray:
    from multinet.trajectory import predict_paths

    return predict_paths(steer[None], motor[None], car=geometry.car, dt=geometry.dt)


@router.get("/trajectories/{frame}", response_model=TrajectoriesPublic, responses=ERRORS)
def read_trajectories(
    entry: RunDep,
    frame: Frame,
    live: LiveDep,
    models: Annotated[str, Query(max_length=1024, description="comma-separated model names")] = "",
    min_px: Annotated[float, Query(ge=0, le=2000, description=(
        "draw the longest path at least this long (image pixels): the pixels of every path are "
        "stretched by the answer's `scale` (metres in `path` are not)"))] = 0,
) -> TrajectoriesPublic:
    """Ground-truth and predicted 10-step paths: car frame (m) and left-camera pixels."""
    from multinet.trajectory import ParamsError, drawn_scale, future_controls, run_geometry

    _check_frame(entry, frame)
    run = entry.run
    try:
        geometry = run_geometry(run)
    except ParamsError as e:
        raise HTTPException(422, str(e)) from None
    span = slice(frame, frame + geometry.stride * 10 + 1)  # the moment and its 10 targets
    steer, motor = future_controls(run.steer[span], run.motor[span], geometry.stride)  # (k, 10)
    wanted: dict[str, tuple[np.ndarray, Any]] = {}
    for model in _model_list(models):
        pred = model_errors(live.moment, model, entry, frame)  # (20,)
        stride = model_errors(live.stride, model)  # the model's steps may be longer
        wanted[model] = pred, geometry if stride == geometry.stride else run_geometry(run, stride)
    grounds = [_ground(steer[0], motor[0], geometry)]
    grounds += [_ground(pred[:10], pred[10:], own) for pred, own in wanted.values()]
    scale = drawn_scale(np.concatenate(grounds), geometry.camera, min_px)
    return TrajectoriesPublic(
        frame=frame, dt=geometry.dt, scale=scale,
        ground_truth=_path(steer[0], motor[0], geometry, scale),
        models={m: _path(pred[:10], pred[10:], own, scale) for m, (pred, own) in wanted.items()},
    )


def _model_list(models: str) -> list[str]:
    names = [m.strip() for m in models.split(",") if m.strip()]
    if len(names) > 8:
        raise HTTPException(422, f"at most 8 models at once, got {len(names)}")
    return list(dict.fromkeys(names))


__all__ = ["LiveModels", "router"]
