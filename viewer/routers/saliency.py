"""Saliency: which pixels of a moment's four images drove a model's 10th steer and motor value,
under each behavioral mode (`multinet.saliency`: gradient x input), as 8-bit heat maps."""

from __future__ import annotations

import base64
import json
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Response
from pydantic import BaseModel

from multinet.saliency import IMAGES, METHOD, OUTPUTS
from viewer.deps import LiveDep, RunDep, SaliencyDep
from viewer.routers.predictions import ERRORS, Frame, ModelName, _check_frame, model_errors

router = APIRouter(prefix="/runs/{name}", tags=["saliency"])


class SaliencyMapPublic(BaseModel):
    mode: str  # the behavioral mode the network was given
    output: Literal["steer", "motor"]  # the 10th steer or the 10th motor value
    value: float  # that output under this mode
    scale: float  # the gradient x input value that 255 stands for (one scale for the 4 images)
    shares: list[float]  # each image's fraction of the map's total, in `images` order
    pixels: list[str]  # per image: base64 of height x width uint8, row-major


class SaliencyPublic(BaseModel):
    model: str
    frame: int
    method: str
    recorded_mode: str  # the moment's behavioral mode (effective labels)
    modes: list[str]  # the model's modes, every one the maps can be asked for
    images: list[str]  # the four images: left t-1, right t-1, left t, right t
    height: int
    width: int
    seconds: float  # what computing the moment's maps took (0 when cached is not said)
    maps: list[SaliencyMapPublic]


def _names(text: str, allowed: list[str] | tuple[str, ...], what: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise HTTPException(422, f"{what} {unknown} not among {', '.join(allowed)}")
    return names or list(allowed)


@router.get("/saliency/{frame}", response_model=SaliencyPublic, responses=ERRORS)
def read_saliency(
    entry: RunDep,
    frame: Frame,
    model: ModelName,
    live: LiveDep,
    saliency: SaliencyDep,
    modes: Annotated[str, Query(max_length=128, description="comma-separated modes (all)")] = "",
    outputs: Annotated[str, Query(max_length=32, description="steer, motor or both (both)")] = "",
) -> Response:
    """The moment's maps under each mode asked (default all of the model's), for each output.

    Computed on the first request (a fraction of a second on a CPU), then cached per moment.
    """
    _check_frame(entry, frame)
    info = model_errors(live.info, model)
    want_modes = _names(modes, info.modes, "modes")
    want_outputs = _names(outputs, OUTPUTS, "outputs")
    maps = model_errors(saliency.moment, model, entry, frame)
    names = entry.run.behavioral_names
    recorded = int(entry.label_state().behavioral[frame])
    body = {
        "model": model,
        "frame": frame,
        "method": METHOD,
        "recorded_mode": names[recorded] if recorded < len(names) else str(recorded),
        "modes": list(info.modes),
        "images": list(IMAGES),
        "height": int(maps.maps[0].heat.shape[1]) if maps.maps else 0,
        "width": int(maps.maps[0].heat.shape[2]) if maps.maps else 0,
        "seconds": round(maps.seconds, 4),
        "maps": [
            {"mode": m.mode, "output": m.output, "value": m.value, "scale": m.scale,
             "shares": list(m.shares),
             "pixels": [base64.b64encode(image.tobytes()).decode("ascii") for image in m.heat]}
            for m in maps.maps if m.mode in want_modes and m.output in want_outputs
        ],
    }
    return Response(json.dumps(body, separators=(",", ":")), media_type="application/json")


__all__ = ["router"]
