"""Counterfactual modes of a run, computed off the request path and cached like predictions.

`multinet.counterfactual` says what they are (each mode the model knows, through the one
Predictor; sensitivity in metres at the 10th step); this module keeps them for the server, the
way `viewer.live.LiveModels` keeps predictions: the first request queues the run on a
background thread and gets "computing" with the progress, later ones the cached result; a
failure is kept with its reason under the same key; results also go atomically to
`WORKSPACE/.cache/counterfactuals/`, so a restarted server does not recompute.

The key is (model, the checkpoint files' content stamp, the run's content digest). Unlike
predictions, the labels digest is not part of it: every mode is predicted whatever the labels
say, so a label edit changes which path is the recorded (effective) one, read from the labels at
answer time, and nothing that was computed. A single moment (three forward passes, about 30 ms)
is computed on the spot.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from multinet.counterfactual import ModeSensitivity, predict_modes, run_sensitivity
from multinet.trajectory import ParamsError, RunGeometry, run_geometry
from viewer.live import (
    FAILURES,
    MEMORY_CACHE,
    Failed,
    LiveModels,
    ModelError,
    Pending,
    load_npy,
    save_npy,
)
from viewer.store import OpenRun


@dataclass(frozen=True)
class RunCounterfactuals:
    """A model's predictions of every frame of a run under each of its modes, and how far apart
    they take the car."""

    values: np.ndarray  # (N, M, 20) float32: frame, the model's mode, 10 steer then 10 motor
    modes: tuple[str, ...]  # the model's own mode order
    stride: int  # the model's frames between predicted steps
    sensitivity: ModeSensitivity  # per frame, metres at the 10th step


def geometry(entry: OpenRun, stride: int) -> RunGeometry:
    """The run's car and camera at the model's stride; ModelError (422) when they are bad."""
    try:
        return run_geometry(entry.run, stride)
    except ParamsError as e:
        raise ModelError(str(e)) from None


def effective_modes(live: LiveModels, model: str, entry: OpenRun) -> np.ndarray:
    """(N,) each frame's recorded (effective, labels applied) mode in the model's order; -1
    where the model does not know it (its paths are still drawn, none marked as recorded)."""
    from multinet.predict import ModeMap, PredictionError, behavioral_of_run

    info = live.info(model)
    try:
        own = behavioral_of_run(entry.run.behavioral_names, entry.label_state().behavioral)
    except PredictionError:
        return np.full(len(entry.run), -1, dtype=np.int64)
    return ModeMap(info.modes, model)(own)


class LiveCounterfactuals:
    """Counterfactual predictions per (model files, run), computed on one background thread."""

    def __init__(self, live: LiveModels) -> None:
        self.live = live
        self._lock = threading.Lock()
        self._ready: OrderedDict[tuple[str, ...], RunCounterfactuals] = OrderedDict()
        self._pending: dict[tuple[str, ...], Pending] = {}
        self._failed: OrderedDict[tuple[str, ...], Failed] = OrderedDict()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="counterfactual")

    def run(self, model: str, entry: OpenRun) -> RunCounterfactuals | Pending | Failed:
        """Ready counterfactuals, Pending with progress, or Failed (why), as `run_predictions`."""
        predictor, stamp = self.live.predictor(model)
        key = (model, stamp, entry.run.content_digest)
        with self._lock:
            ready = self._ready.get(key)
            if ready is not None:
                self._ready.move_to_end(key)
                return ready
            known = self._pending.get(key) or self._failed.get(key)
            if known is not None:
                return known
            pending = self._pending[key] = Pending()
        try:
            stride = self.live.stride(model)
            geo = geometry(entry, stride)
        except ModelError as e:
            return self._fail(key, Failed(str(e), 422))
        self._pool.submit(self._compute, key, predictor, entry, stride, geo, pending)
        return pending

    def _fail(self, key: tuple[str, ...], failed: Failed) -> Failed:
        with self._lock:
            self._pending.pop(key, None)
            self._failed[key] = failed
            while len(self._failed) > FAILURES:
                self._failed.popitem(last=False)
        return failed

    def _cache_file(self, key: tuple[str, ...]) -> Path:
        model, stamp, run_digest = key  # the run's content digest (multinet.runs.Run)
        folder = self.live.workspace.cache / "counterfactuals" / f"{model}-{stamp}"
        return folder / f"{run_digest}.npy"

    def _compute(self, key: tuple[str, ...], predictor: Any, entry: OpenRun, stride: int,
                 geo: RunGeometry, pending: Pending) -> None:
        from multinet.counterfactual import predict_run_modes
        from multinet.moments import MomentError
        from multinet.predict import PredictionError

        n, modes = len(entry.run), tuple(predictor.modes)
        try:
            path = self._cache_file(key)
            values = load_npy(path, (n, len(modes), 20))
            if values is None:
                values = predict_run_modes(predictor, entry.path, n, len(modes), self.live.batch,
                                           progress=lambda f: setattr(pending, "progress", f))
                save_npy(path, values)
            ready = RunCounterfactuals(values, modes, stride,
                                       run_sensitivity(values, modes, geo))
        except (PredictionError, MomentError, ValueError) as e:
            self._fail(key, Failed(f"counterfactuals of {entry.name} with {key[0]}: {e}", 422))
            return
        except Exception as e:  # noqa: BLE001 - any failure is reported once, never a bare 500
            self._fail(key, Failed(f"counterfactuals of {entry.name} with {key[0]} failed: "
                                   f"{type(e).__name__}: {e}", 500))
            return
        with self._lock:
            self._ready[key] = ready
            while len(self._ready) > MEMORY_CACHE:
                self._ready.popitem(last=False)
            self._pending.pop(key, None)

    def wait(self, model: str, entry: OpenRun, timeout: float = 600.0) -> RunCounterfactuals:
        """Block until ready (the CLI's and the benchmark's way in); raises ModelError."""
        import time

        deadline = time.monotonic() + timeout
        while True:
            result = self.run(model, entry)
            if isinstance(result, RunCounterfactuals):
                return result
            if isinstance(result, Failed):
                raise ModelError(result.reason)
            if time.monotonic() > deadline:
                raise TimeoutError(f"counterfactuals of {model} for {entry.name} not ready in "
                                   f"{timeout} s")
            time.sleep(0.05)

    def moment(self, model: str, entry: OpenRun, frame: int) -> np.ndarray:
        """(M, 20) one frame under every mode: from the cache when the run is done, else now."""
        import torch

        from multinet.moment_images import MomentImages
        from multinet.moments import INPUT_SHAPE

        predictor, stamp = self.live.predictor(model)
        with self._lock:
            ready = self._ready.get((model, stamp, entry.run.content_digest))
        if ready is not None:
            return ready.values[frame]
        x = torch.empty((1, *INPUT_SHAPE))  # (1, 12, 94, 168)
        MomentImages(entry.run).write(frame, x[0])
        try:
            return predict_modes(predictor, x, len(predictor.modes))[0]  # (M, 20)
        except ValueError as e:
            raise ModelError(f"model {model!r}: {e}") from None

    def stop(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


__all__ = ["LiveCounterfactuals", "RunCounterfactuals", "effective_modes", "geometry"]
