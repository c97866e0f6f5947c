"""The live model: checkpoints loaded once, whole-run predictions computed off the request path.

A request for a run's predictions never waits on the network: the first one queues the run on a
background thread and gets "computing" with the progress; later ones get the cached result. The
cache key is (model, the checkpoint files' stamps, run_id, a digest of the effective behavioral
modes and exclusions), since the mode is an input and exclusions move the split: relabelling a
run makes new predictions, undoing finds the old ones again. Results also go to
`WORKSPACE/.cache/predictions/` (atomic), keyed by the modes alone (an exclusion rescoring reads
them back, it does not predict again), so a restarted server does not recompute. A single
moment is cheap (about 10 ms) and is computed on the spot.

What a prediction means is `multinet.predict`'s: the run's labels reach the model through its
mode map, prediction k of moment t belongs to frame t + (k+1) * stride, and the per-frame
errors and split are the ones `multinet-view evaluate` scores. A failed computation is kept
(with its reason) under the same key, so polling does not redo the failing work; a new
checkpoint file or a label edit makes a new key and a new try.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from multinet.predict import RunPrediction
from viewer.store import OpenRun, RunStore
from viewer.workspace import Workspace

MEMORY_CACHE = 16  # whole-run prediction arrays kept in memory (a 10,000-frame run: 800 kB)
FAILURES = 256  # failed (model, run) keys remembered


class ModelNotFound(KeyError):
    def __str__(self) -> str:
        return f"no model named {self.args[0]!r} in the workspace's models/"


class ModelError(ValueError):
    """A model that cannot be loaded or cannot predict for this run; the message says why."""


@dataclass
class Pending:
    progress: float = 0.0


@dataclass(frozen=True)
class Failed:
    """A whole-run prediction that failed: 422 when the model cannot predict this run (its modes,
    its file), 500 for anything else; reported as is until the model or the labels change."""

    reason: str
    status: int = 422


Ready = RunPrediction  # a model's predictions of a run, aligned and scored (multinet.predict)


def _stamp(paths: list[Path]) -> str:
    h = hashlib.sha1()
    for p in paths:
        st = p.stat()
        h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:12]


class LiveModels:
    """Models of a workspace, their predictors, and a per-(model, run) prediction cache."""

    def __init__(
        self, workspace: Workspace, store: RunStore, *, batch: int = 64, device: str = "auto"
    ) -> None:
        self.workspace, self.store, self.batch = workspace, store, batch
        self.device = device
        self._lock = threading.Lock()
        self._predictors: dict[tuple[str, str], Any] = {}
        self._load_locks: dict[str, threading.Lock] = {}
        self._ready: OrderedDict[tuple[str, ...], Ready] = OrderedDict()
        self._pending: dict[tuple[str, ...], Pending] = {}
        self._failed: OrderedDict[tuple[str, ...], Failed] = OrderedDict()
        self._listing: tuple[tuple, list[Any]] | None = None
        self._load_failures: dict[tuple[str, str], str] = {}  # (model, files' stamp) -> why
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="predict")

    # ---- models ---------------------------------------------------------------------------

    def models(self) -> list[Any]:
        """ModelInfo of every checkpoint (MTL groups as one), read from headers only.

        Listed again only when a file in models/ is added, removed or rewritten: every
        prediction request asks, and reading the headers costs milliseconds.
        """
        from multinet.checkpoints import list_models

        folder = self.workspace.models
        try:
            stamp = tuple(sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns)
                                 for p in folder.glob("*.safetensors")))
        except OSError:  # a file vanished while listing: list afresh
            stamp = None
        with self._lock:
            if stamp is not None and self._listing is not None and self._listing[0] == stamp:
                return self._listing[1]
        infos = list_models(folder)
        with self._lock:
            self._listing = (stamp, infos) if stamp is not None else None
        return infos

    def info(self, name: str) -> Any:
        """The listed model; ModelError when its checkpoint could not be read (the reason)."""
        for info in self.models():
            if info.name == name:
                if info.error is not None:
                    raise ModelError(f"model {name!r} cannot be used: {info.error}")
                return info
        raise ModelNotFound(name)

    def stride(self, name: str) -> int:
        """Frames between a model's predicted steps (the stride it was trained with)."""
        return self._moment_config(self.info(name)).stride

    @staticmethod
    def _moment_config(info: Any) -> Any:
        from multinet.predict import PredictionError, moment_config

        try:
            return moment_config(info.meta)
        except PredictionError as e:
            raise ModelError(f"model {info.name!r}: {e}") from None

    def predictor(self, name: str) -> tuple[Any, str]:
        """The loaded Predictor and its checkpoint stamp; loaded once per stamp."""
        from multinet.checkpoints import CheckpointError, load_predictor

        info = self.info(name)
        try:
            stamp = _stamp(info.paths)
        except OSError as e:
            raise ModelError(f"model {name!r}: {e}") from None
        with self._lock:
            lock = self._load_locks.setdefault(name, threading.Lock())
        with lock:
            cached = self._predictors.get((name, stamp))
            failed = self._load_failures.get((name, stamp))
            if failed is not None:  # the same files failed before: say so, do not reload
                raise ModelError(failed)
            if cached is None:
                try:
                    cached = load_predictor(info, _device(self.device))
                except (CheckpointError, ValueError, TypeError, KeyError, RuntimeError,
                        OSError) as e:
                    reason = f"model {name!r} cannot be loaded: {e}"
                    with self._lock:
                        self._load_failures[(name, stamp)] = reason
                    raise ModelError(reason) from None
                with self._lock:
                    for key in [k for k in self._predictors if k[0] == name]:
                        del self._predictors[key]
                    self._predictors[(name, stamp)] = cached
        return cached, stamp

    def model_modes(self, name: str, entry: OpenRun, behavioral: np.ndarray) -> np.ndarray:
        """(N,) the run's effective labels in the model's own mode order (`multinet.predict`)."""
        from multinet.predict import PredictionError, run_model_modes

        info = self.info(name)
        try:
            return run_model_modes(info.modes, entry.run.behavioral_names, behavioral,
                                   model=f"model {name!r}", where=f"run {entry.name!r}")
        except PredictionError as e:
            raise ModelError(str(e)) from None

    # ---- whole runs ---------------------------------------------------------------------

    def run_predictions(self, model: str, entry: OpenRun) -> Ready | Pending | Failed:
        """Ready predictions, Pending with progress (queued or running), or Failed (why).

        A failure stays the answer for this (model files, run, labels) until one changes.
        """
        predictor, stamp = self.predictor(model)
        state = entry.label_state()
        key = (model, stamp, entry.run.run_id, state.digest)
        with self._lock:
            ready = self._ready.get(key)
            if ready is not None:
                self._ready.move_to_end(key)
                return ready
            known = self._pending.get(key) or self._failed.get(key)
            if known is not None:
                return known
        try:
            modes = self.model_modes(model, entry, state.behavioral)
            config = self._moment_config(self.info(model))
        except ModelError as e:
            return self._fail(key, Failed(str(e), 422))
        with self._lock:
            pending = self._pending.setdefault(key, Pending())
        values_file = self._cache_file(model, stamp, entry.run.run_id, state.modes_digest)
        self._pool.submit(self._compute, key, values_file, predictor, entry, modes,
                          state.behavioral, config, pending)
        return pending

    def _fail(self, key: tuple[str, ...], failed: Failed) -> Failed:
        with self._lock:
            self._pending.pop(key, None)
            self._failed[key] = failed
            while len(self._failed) > FAILURES:
                self._failed.popitem(last=False)
        return failed

    def wait(self, model: str, entry: OpenRun, timeout: float = 120.0) -> Ready:
        """Block until the run's predictions are ready (benchmarks, export); raises ModelError."""
        import time

        deadline = time.monotonic() + timeout
        while True:
            result = self.run_predictions(model, entry)
            if isinstance(result, Ready):
                return result
            if isinstance(result, Failed):
                raise ModelError(result.reason)
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"predictions of {model} for {entry.name} not ready in {timeout} s"
                )
            time.sleep(0.05)

    def _cache_file(self, model: str, stamp: str, run_id: str, modes_digest: str) -> Path:
        """The values on disk: keyed by the modes alone, as exclusions do not change them."""
        folder = self.workspace.cache / "predictions" / f"{model}-{stamp}"
        return folder / f"{run_id}-{modes_digest}.npy"

    def _compute(
        self,
        key: tuple[str, ...],
        path: Path,
        predictor: Any,
        entry: OpenRun,
        modes: np.ndarray,
        behavioral: np.ndarray,
        config: Any,
        pending: Pending,
    ) -> None:
        from multinet.moments import MomentError
        from multinet.predict import PredictionError, predict_run

        try:
            values = load_npy(path, (len(entry.run), 20))
            if values is None:
                values = predict_run(
                    predictor, entry.path, modes, self.batch,
                    progress=lambda f: setattr(pending, "progress", f),
                )
                save_npy(path, values)
            ready = RunPrediction.of(values, entry.path, behavioral, config)
        except (PredictionError, MomentError, ValueError) as e:  # the model cannot do this run
            self._fail(key, Failed(f"predicting {entry.name} with {key[0]}: {e}", 422))
            return
        except Exception as e:  # noqa: BLE001 - any failure is reported once, never a bare 500
            reason = f"predicting {entry.name} with {key[0]} failed: {type(e).__name__}: {e}"
            self._fail(key, Failed(reason, 500))
            return
        with self._lock:
            self._ready[key] = ready
            while len(self._ready) > MEMORY_CACHE:
                self._ready.popitem(last=False)
            self._pending.pop(key, None)

    # ---- one moment ---------------------------------------------------------------------

    def moment(self, model: str, entry: OpenRun, frame: int) -> np.ndarray:
        """(20,) prediction at one frame: from the cache when the run is done, else computed now."""
        predictor, stamp = self.predictor(model)
        state = entry.label_state()
        with self._lock:
            ready = self._ready.get((model, stamp, entry.run.run_id, state.digest))
        if ready is not None:
            return ready.values[frame]
        import torch

        from multinet.moment_images import MomentImages
        from multinet.moments import INPUT_SHAPE

        own = self.model_modes(model, entry, state.behavioral[frame : frame + 1])
        x = torch.empty((1, *INPUT_SHAPE))  # (1, 12, 94, 168)
        MomentImages(entry.run).write(frame, x[0])
        try:
            return predictor(x, torch.from_numpy(own))[0].numpy()  # (20,)
        except ValueError as e:
            raise ModelError(f"model {model!r}: {e}") from None

    def stop(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


def _device(name: str) -> str:
    """`auto` is the GPU when there is one: a whole run then takes seconds, not a minute."""
    if name != "auto":
        return name
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def load_npy(path: Path, shape: tuple[int, ...]) -> np.ndarray | None:
    """A cached array of this shape, or None (absent, unreadable, or of another shape)."""
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    return values if values.shape == shape else None


def save_npy(path: Path, values: np.ndarray) -> None:
    """Atomic: temp file, fsync, rename. A failed write only costs a recompute."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".", suffix=".npy.tmp")
        with os.fdopen(fd, "wb") as fh:
            np.save(fh, values, allow_pickle=False)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError:
        pass
