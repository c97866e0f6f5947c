"""Saliency maps of moments for the page and the Rerun export, computed once per moment, cached.

What a map means is `multinet.saliency`'s (gradient x input, every mode of the model in one
backward pass). A moment costs a fraction of a second on two cores, so maps are computed on the
request, one moment at a time (a scrubbing page cannot start one computation per frame at
once), and kept in memory as the 8-bit heat the page draws (`heat_uint8`): about 380 kB a moment
for three modes, `CACHE` moments. The key is (model, its files' stamp, run, frame): the maps
depend on the images and the model only, not on the run's labels (every mode is computed; the
recorded one is named in the answer, from the labels of the moment the request is made).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from viewer.live import LiveModels, ModelError
from viewer.store import OpenRun

CACHE = 32  # moments' maps kept


@dataclass(frozen=True)
class MapHeat:
    """One (mode, output) map of a moment as the page draws it."""

    mode: str
    output: str
    value: float  # the output the map explains (10th steer or motor under this mode)
    scale: float  # the gradient x input value that 255 stands for
    shares: tuple[float, ...]  # each image's fraction of the map's total
    heat: np.ndarray  # (4, 94, 168) uint8


@dataclass(frozen=True)
class MomentMaps:
    frame: int
    seconds: float  # what computing them took
    maps: tuple[MapHeat, ...]


def to_heat(frame: int, saliency, seconds: float) -> MomentMaps:
    """`multinet.saliency.Saliency` -> the 8-bit maps, one scale per (mode, output)."""
    from multinet.saliency import OUTPUTS, heat_uint8

    shares = saliency.shares()  # (M, 2, 4)
    maps = []
    for m, mode in enumerate(saliency.modes):
        for o, output in enumerate(OUTPUTS):
            heat, scale = heat_uint8(saliency.maps[m, o])
            maps.append(MapHeat(mode, output, float(saliency.values[m, o]), scale,
                                tuple(float(s) for s in shares[m, o]), heat))
    return MomentMaps(frame, seconds, tuple(maps))


class SaliencyCache:
    """Per-moment maps of the live models, computed one moment at a time."""

    def __init__(self, live: LiveModels, size: int = CACHE) -> None:
        self.live = live
        self.size = size
        self._maps: OrderedDict[tuple, MomentMaps] = OrderedDict()
        self._lock = threading.Lock()  # the cache
        self._compute = threading.Lock()  # one moment computed at a time

    def moment(self, model: str, entry: OpenRun, frame: int) -> MomentMaps:
        """Every mode's maps of the moment at `frame`; ModelError when the model cannot."""
        predictor, stamp = self.live.predictor(model)
        key = (model, stamp, entry.run.run_id, frame)
        with self._lock:
            hit = self._maps.get(key)
            if hit is not None:
                self._maps.move_to_end(key)
                return hit
        with self._compute:
            with self._lock:  # another request may have made it while this one waited
                hit = self._maps.get(key)
            if hit is None:
                hit = self._make(predictor, entry, frame)
                with self._lock:
                    self._maps[key] = hit
                    while len(self._maps) > self.size:
                        self._maps.popitem(last=False)
        return hit

    @staticmethod
    def _make(predictor, entry: OpenRun, frame: int) -> MomentMaps:
        import time

        import torch

        from multinet.moment_images import MomentImages
        from multinet.moments import INPUT_SHAPE
        from multinet.saliency import SaliencyError, moment_saliency

        x = torch.empty(INPUT_SHAPE)  # (12, 94, 168)
        MomentImages(entry.run, direct=False).write(frame, x)
        start = time.perf_counter()
        try:
            saliency = moment_saliency(predictor, x)
        except (SaliencyError, ValueError, RuntimeError) as e:
            raise ModelError(f"saliency of model {predictor.name!r}: {e}") from None
        return to_heat(frame, saliency, time.perf_counter() - start)


__all__ = ["CACHE", "MapHeat", "MomentMaps", "SaliencyCache", "to_heat"]
