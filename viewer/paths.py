"""What only the views need to draw a moment's paths: colours as RGB and the default stride.

The paths themselves come from the one trajectory model (`multinet.trajectory`: the batched
bicycle, future controls, projection, world transforms) and the predictions' layout from
`multinet.predict`; the colours from the one palette (`viewer.palette`), here as the (r, g, b)
tuples Rerun and viser take.
"""

from __future__ import annotations

from viewer.palette import GROUND_TRUTH, MODELS, rgb

STRIDE = 1  # frames between a moment's values when the model does not say: the paper's 33 ms
GT_COLOR = rgb(GROUND_TRUTH)
MODEL_COLORS = tuple(rgb(c) for c in MODELS)


def series_color(index: int) -> tuple[int, int, int]:
    """The colour of the `index`-th model (the palette's order)."""
    return MODEL_COLORS[index % len(MODEL_COLORS)]


__all__ = ["GT_COLOR", "MODEL_COLORS", "STRIDE", "series_color"]
