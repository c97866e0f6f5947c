"""What only the views need beside the core: the default stride of a moment's values.

The paths themselves come from the one trajectory model (`multinet.trajectory`: the batched
bicycle, future controls, projection, world transforms), the predictions' layout from
`multinet.predict`, and every colour from the one palette (`viewer.palette`).
"""

from __future__ import annotations

STRIDE = 1  # frames between a moment's values when the model does not say: the paper's 33 ms

__all__ = ["STRIDE"]
