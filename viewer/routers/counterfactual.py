"""Counterfactual modes: a model's paths under every behavioral mode it knows, at a frame or a
frame range, and the run's mode-sensitivity lane and summary (`multinet.counterfactual`).

Paths are the one trajectory model's (`multinet.trajectory.predict_paths`), projected into the
left camera; each mode in its palette colour, the recorded (effective) mode's path marked.
Whole-run answers are 202 with progress until `viewer.counterfactuals` has them.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Response
from fastapi import Path as PathParam

from multinet.counterfactual import (
    NO_DIFFERENCE_M,
    mode_paths,
    model_summary,
    pair_name,
    sensitivity,
    summary,
)
from multinet.trajectory import drawn_scale, image_strips
from viewer.counterfactuals import RunCounterfactuals, effective_modes, geometry
from viewer.deps import CounterfactualsDep, LiveDep, RunDep, StoreDep, open_run
from viewer.live import Failed, Pending
from viewer.palette import behavioral_color
from viewer.routers.predictions import _json, _numbers, model_errors
from viewer.routers.runs import NOT_FOUND
from viewer.schemas import MAX_FRAME, ErrorPublic
from viewer.store import OpenRun

MinPx = Annotated[float, Query(ge=0, le=2000, description=(
    "draw the longest path at least this long (image pixels): pixels stretched by `scale`"))]
router = APIRouter(prefix="/runs/{name}", tags=["counterfactuals"])
model_router = APIRouter(prefix="/models/{model}", tags=["counterfactuals"])
ModelName = Annotated[str, Query(min_length=1, max_length=128, description="a model name")]
Frame = Annotated[int, PathParam(ge=-MAX_FRAME, le=MAX_FRAME)]
MAX_RANGE = 300  # frames of paths in one answer: 10 s at 30 Hz, about 300 kB of JSON
ERRORS = {
    **NOT_FOUND,
    422: {"model": ErrorPublic, "description": "a bad frame, or the model cannot predict"},
}
COMPUTING = {202: {"description": "still computing: {status, progress, model, run}"},
             500: {"model": ErrorPublic, "description": "the computation failed (the reason)"}}


def _frame(entry: OpenRun, frame: int, what: str = "frame") -> int:
    """A frame of the run, or 422 naming the run's frames (the run exists; the number is bad)."""
    n = len(entry.run)
    if not 0 <= frame < n:
        raise HTTPException(422, f"{what} {frame} out of range: run {entry.name!r} has frames "
                                 f"0..{n - 1}")
    return frame


def _whole_run(cf: CounterfactualsDep, model: str, entry: OpenRun) -> RunCounterfactuals | Response:
    """The run's counterfactuals, or the 202 answer with progress; a failure is its status."""
    result = model_errors(cf.run, model, entry)
    if isinstance(result, Failed):
        raise HTTPException(result.status, result.reason)
    if isinstance(result, Pending):
        return _json({"status": "computing", "progress": result.progress, "model": model,
                      "run": entry.name}, 202)
    return result


def _mode_path(values: np.ndarray, mode: str, recorded: bool, ground: np.ndarray,
               uv: np.ndarray, ok: np.ndarray) -> dict[str, Any]:
    return {
        "color": behavioral_color(mode),
        "recorded": bool(recorded),
        "steer": _numbers(values[:10]),
        "motor": _numbers(values[10:]),
        "path": _numbers(ground),
        "pixels": [[float(u), float(v)] if good else None
                   for (u, v), good in zip(uv, ok, strict=True)],
    }


def _frames_body(values: np.ndarray, modes: tuple[str, ...], recorded: np.ndarray,
                 entry: OpenRun, stride: int, min_px: float = 0) -> dict[str, Any]:
    """(F, M, 20) values of F frames -> every mode's path at each, with the frames' distances;
    with `min_px`, the pixels are stretched by `scale` so the longest path reads (metres not)."""
    geo = geometry(entry, stride)
    paths = mode_paths(values, geo)  # (F, M, 11, 2) metres
    f, m = values.shape[:2]
    scale = drawn_scale(paths.reshape(f * m, -1, 2), geo.camera, min_px)
    uv, ok = image_strips(paths.reshape(f * m, -1, 2) * scale, geo.camera, "left")
    uv, ok = uv.reshape(f, m, -1, 2), ok.reshape(f, m, -1)
    sens = sensitivity(paths, modes)
    return {
        "modes": list(modes),
        "colors": {mode: behavioral_color(mode) for mode in modes},
        "stride": stride,
        "dt": geo.dt,
        "threshold_m": NO_DIFFERENCE_M,
        "scale": scale,
        "moments": [{
            "recorded": modes[int(recorded[i])] if recorded[i] >= 0 else None,
            "sensitivity_m": float(sens.max_m[i]),
            "pairs_m": {pair_name(p): float(sens.pair_m[i, j]) for j, p in enumerate(sens.pairs)},
            "changes_nothing": bool(sens.max_m[i] < NO_DIFFERENCE_M),
            "paths": {mode: _mode_path(values[i, k], mode, recorded[i] == k, paths[i, k],
                                       uv[i, k], ok[i, k]) for k, mode in enumerate(modes)},
        } for i in range(f)],
    }


@router.get("/counterfactuals/{frame}", responses=ERRORS)
def read_counterfactual(entry: RunDep, frame: Frame, model: ModelName, live: LiveDep,
                        cf: CounterfactualsDep, min_px: MinPx = 0) -> Response:
    """The model's 10-step path under every mode it knows at one frame (computed now if the run
    is not done): car frame (m) and left-camera pixels, each mode's colour, the recorded mode's
    path marked, and how far apart the modes end at the 10th step."""
    _frame(entry, frame)
    values = model_errors(cf.moment, model, entry, frame)  # (M, 20)
    modes = tuple(model_errors(live.info, model).modes)
    recorded = model_errors(effective_modes, live, model, entry)[frame : frame + 1]
    stride = model_errors(live.stride, model)
    body = model_errors(_frames_body, values[None], modes, recorded, entry, stride, min_px)
    moment = body.pop("moments")[0]
    return _json({"model": model, "run": entry.name, "frame": frame, **body, **moment})


@router.get("/counterfactuals", responses={**ERRORS, **COMPUTING})
def read_counterfactual_range(
    entry: RunDep, model: ModelName, live: LiveDep, cf: CounterfactualsDep,
    start: Annotated[int, Query(ge=-MAX_FRAME, le=MAX_FRAME, description="first frame")] = 0,
    stop: Annotated[int | None, Query(ge=-MAX_FRAME, le=MAX_FRAME,
                                      description="frame after the last (default start + 1)")]
    = None,
) -> Response:
    """Every mode's path at frames start..stop-1 (at most 300), from the whole run's
    counterfactuals: 202 with progress until they are computed, then 200."""
    _frame(entry, start, "start")
    stop = start + 1 if stop is None else stop
    if not start < stop <= len(entry.run):
        raise HTTPException(422, f"stop {stop} must be after start {start} and at most "
                                 f"{len(entry.run)}, the run's frames")
    if stop - start > MAX_RANGE:
        raise HTTPException(422, f"at most {MAX_RANGE} frames at once, asked for {stop - start}")
    result = _whole_run(cf, model, entry)
    if isinstance(result, Response):
        return result
    recorded = model_errors(effective_modes, live, model, entry)[start:stop]
    body = model_errors(_frames_body, result.values[start:stop], result.modes, recorded, entry,
                 result.stride)
    return _json({"status": "ready", "model": model, "run": entry.name, "start": start,
                  "stop": stop, **body})


@router.get("/sensitivity", responses={**ERRORS, **COMPUTING})
def read_sensitivity(entry: RunDep, model: ModelName, cf: CounterfactualsDep) -> Response:
    """The mode-sensitivity lane: per frame, metres between the modes' 10th-step positions (the
    largest pair, and each pair), whether the mode changes nothing there, and the run's summary
    (`ignores_mode` when the distance is exactly 0 at every moment)."""
    result = _whole_run(cf, model, entry)
    if isinstance(result, Response):
        return result
    sens = result.sensitivity
    return _json({
        "status": "ready", "model": model, "run": entry.name, "frames": sens.frames,
        "modes": list(sens.modes), "pairs": [pair_name(p) for p in sens.pairs],
        "stride": result.stride, "threshold_m": NO_DIFFERENCE_M,
        "max_m": _numbers(sens.max_m),
        "pair_m": {pair_name(p): _numbers(sens.pair_m[:, i]) for i, p in enumerate(sens.pairs)},
        "changes_nothing": sens.changes_nothing().tolist(),
        "summary": summary(sens),
    })


@router.get("/sensitivity/summary", responses={**ERRORS, **COMPUTING})
def read_sensitivity_summary(entry: RunDep, model: ModelName, cf: CounterfactualsDep) -> Response:
    """The run's numbers alone, as `multinet-view sensitivity` writes them: median metres per
    mode pair, the fraction of moments where the mode changes nothing, `ignores_mode`."""
    result = _whole_run(cf, model, entry)
    if isinstance(result, Response):
        return result
    return _json({"status": "ready", "model": model, "run": entry.name,
                  **summary(result.sensitivity)})


@model_router.get("/sensitivity", responses={**ERRORS, **COMPUTING})
def read_model_sensitivity(
    model: Annotated[str, PathParam(min_length=1, max_length=128)], store: StoreDep,
    cf: CounterfactualsDep,
    runs: Annotated[str, Query(max_length=4096, description="comma-separated run names "
                                                           "(default: every run)")] = "",
) -> Response:
    """One model over several runs: each run's summary and all of them pooled (a long run
    weighs more), as the `all` row of `multinet-view sensitivity`. 202 with each run's
    progress until every run is computed; runs that cannot be read are listed in `skipped`."""
    names = list(dict.fromkeys(r.strip() for r in runs.split(",") if r.strip()))
    skipped: dict[str, str] = {}
    entries = []
    for name in names or store.names():
        try:
            entries.append(open_run(store, name))
        except HTTPException as e:
            if names:  # a run asked for by name: its 404 / 422
                raise
            skipped[name] = str(e.detail)
    results = {e.name: model_errors(cf.run, model, e) for e in entries}
    for name, r in results.items():
        if isinstance(r, Failed):
            raise HTTPException(r.status, f"{name}: {r.reason}")
    if any(isinstance(r, Pending) for r in results.values()):
        progress = {n: 1.0 if isinstance(r, RunCounterfactuals) else r.progress
                    for n, r in results.items()}
        return _json({"status": "computing", "progress": progress, "model": model}, 202)
    if not results:
        raise HTTPException(422, "no readable runs to summarize")
    return _json({"status": "ready", "model": model, "threshold_m": NO_DIFFERENCE_M,
                  "runs": {n: summary(r.sensitivity) for n, r in results.items()},
                  "all": model_summary([r.sensitivity for r in results.values()]),
                  "skipped": skipped})


__all__ = ["model_router", "router"]
