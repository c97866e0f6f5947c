"""The one palette: ground truth, each model, each behavioral and operation mode.

The page (through `GET /api/v1/palette` and each model's `color`), the Rerun view and the viser
scene all take their colours from here, so a series has one colour everywhere. Colours are
chosen to read on the camera frames (grey path, green shrubs), on the page's white charts and on
Rerun's dark background alike.

This module decides the set. Which model wears which colour is `viewer.model_colours`: chosen
once, when the workspace first sees a model, and kept in the workspace (models/colours.json), so
adding a model never moves another's colour. `model_colors` below is the fallback for names
outside a workspace (a recording written without one).
"""

from __future__ import annotations

from collections.abc import Iterable

GROUND_TRUTH = "#0ca678"
MODELS = ("#d6336c", "#7048e8", "#f08c00", "#1c7ed6", "#862e9c", "#c92a2a")
BEHAVIORAL = {"direct": "#3f7fe0", "follow": "#2fa36b", "furtive": "#e0932b"}
OPERATION = {"expert": "#c9ced6", "autonomous": "#8fb3e8", "correctional": "#e5484d"}
FALLBACK = "#888888"
EXCLUDED = "#1b1f24"  # the hatch over frames a person excluded from the data (timeline)
# the timeline's marker lanes (web/marker-lanes.js): reviewed ranges, worst moments, the largest
# disagreements, health findings and the takeover cue's onsets (worst moments draw in each model's
# colour, takeovers in the correction colour; "worst" is the lane's swatch)
MARKERS = {"review": "#5f7a99", "worst": "#c92a2a", "disagree": "#7048e8", "health": "#e0932b",
           "cue": "#1b1f24"}  # takeovers: OPERATION["correctional"]
SALIENCY = "#ff2a00"  # saliency heat: this colour, as opaque as the pixel mattered
# the 3D scenes' own things (viser; Rerun's live world), not series: the world and the cars
SCENE = {"ground": "#78965f", "path": "#b9b4aa", "edge": "#5a5a5a", "shrub": "#327832",
         "cone": "#ff7800", "box": "#966e46", "car": "#c82828", "lead": "#3c3cc8",
         "trace": "#ffffff"}

RGB = tuple[int, int, int]


def rgb(hex_color: str) -> RGB:
    """'#rrggbb' -> (r, g, b), the form Rerun and viser take."""
    h = hex_color.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def rgba32(hex_color: str, alpha: int = 0xFF) -> int:
    """'#rrggbb' -> 0xRRGGBBAA, the packed form of Rerun's colour components."""
    r, g, b = rgb(hex_color)
    return (r << 24) | (g << 16) | (b << 8) | alpha


def model_colors(names: Iterable[str]) -> dict[str, str]:
    """Each model's colour by its place among these sorted names: for names outside a workspace
    only (a workspace keeps each model's colour for life: viewer.model_colours)."""
    ordered = sorted(set(names))
    return {name: MODELS[i % len(MODELS)] for i, name in enumerate(ordered)}


def behavioral_color(name: str) -> str:
    return BEHAVIORAL.get(name, FALLBACK)


def operation_color(name: str) -> str:
    return OPERATION.get(name, FALLBACK)


def public() -> dict[str, object]:
    """The palette as the API serves it."""
    return {
        "ground_truth": GROUND_TRUTH,
        "models": list(MODELS),
        "behavioral": dict(BEHAVIORAL),
        "operation": dict(OPERATION),
        "fallback": FALLBACK,
        "excluded": EXCLUDED,
        "saliency": SALIENCY,
        "markers": dict(MARKERS),
    }


__all__ = [
    "BEHAVIORAL",
    "EXCLUDED",
    "FALLBACK",
    "GROUND_TRUTH",
    "MARKERS",
    "MODELS",
    "OPERATION",
    "SALIENCY",
    "SCENE",
    "behavioral_color",
    "model_colors",
    "operation_color",
    "public",
    "rgb",
    "rgba32",
]
