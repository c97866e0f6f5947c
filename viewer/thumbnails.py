"""Run thumbnails for the runs list: a small JPEG of a run's middle frame, made once.

The middle frame, not the first: every sample run starts standing at the kerb, so first frames
look alike. A JPEG frame is decoded at reduced size by libjpeg's DCT scaling (simplejpeg's
min_width), which skips most of the decode; the result is kept in memory per run file version
and sent with an immutable cache header, since a run file never changes once written.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np
import simplejpeg

from multinet.runs import encode_jpeg
from viewer.store import OpenRun

THUMB_WIDTH = 84  # pixels: half the paper's 168 x 94 frame, two rows of text tall in the list
THUMB_QUALITY = 70  # a thumbnail is a hint; about 2 KB at this quality
MAX_THUMBS = 4096  # ~8 MB at 2 KB each: every run of a 500-run workspace, eight times over


def thumbnail(entry: OpenRun) -> bytes:
    """The run's middle left frame, about THUMB_WIDTH wide, as JPEG bytes."""
    run = entry.run
    i = len(run) // 2
    if run.encoding == "jpeg":
        small_h = max(1, run.height * THUMB_WIDTH // max(run.width, 1))
        image = simplejpeg.decode_jpeg(run.jpeg(i), min_width=THUMB_WIDTH, min_height=small_h)
    else:
        step = max(1, run.width // THUMB_WIDTH)
        image = np.ascontiguousarray(run.frame(i)[::step, ::step])
    return encode_jpeg(image, THUMB_QUALITY)


class Thumbnails:
    """Thumbnails per (run file, its stamp), least recently used dropped beyond MAX_THUMBS."""

    def __init__(self, max_items: int = MAX_THUMBS) -> None:
        self._cache: OrderedDict[tuple[Path, tuple[int, int]], bytes] = OrderedDict()
        self._max = max_items
        self._lock = threading.Lock()

    def get(self, entry: OpenRun) -> bytes:
        key = (entry.path, entry.stamp)
        with self._lock:
            data = self._cache.get(key)
            if data is not None:
                self._cache.move_to_end(key)
                return data
        data = thumbnail(entry)
        with self._lock:
            self._cache[key] = data
            while len(self._cache) > self._max:
                self._cache.popitem(last=False)
        return data
