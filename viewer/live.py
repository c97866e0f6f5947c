"""The live model: checkpoints loaded once, whole-run predictions computed off the request path.

A request for a run's predictions never waits on the network: the first one queues the run on a
background thread and gets "computing" with the progress; later ones get the cached result. The
cache key is (model, the checkpoint files' stamps, run_id, a digest of the effective behavioral
modes), since the mode is an input: relabelling a run makes new predictions, undoing finds the
old ones again. Results also go to `WORKSPACE/.cache/predictions/` (atomic), so a restarted
server does not recompute. A single moment is cheap (about 10 ms) and is computed on the spot.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from viewer.store import OpenRun, RunStore
from viewer.workspace import Workspace

OUTPUTS = 20  # 10 steer then 10 motor
MEMORY_CACHE = 16  # whole-run prediction arrays kept in memory (a 10,000-frame run: 800 kB)


class ModelNotFound(KeyError):
    def __str__(self) -> str:
        return f"no model named {self.args[0]!r} in the workspace's models/"


class ModelError(ValueError):
    """A model that cannot be loaded or cannot predict for this run; the message says why."""


@dataclass
class Pending:
    progress: float = 0.0
    error: str | None = None


@dataclass(frozen=True)
class Ready:
    values: np.ndarray  # (N, 20) float32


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
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="predict")

    # ---- models ---------------------------------------------------------------------------

    def models(self) -> list[Any]:
        """ModelInfo of every checkpoint (MTL groups as one), read from headers only."""
        from multinet.checkpoints import list_models

        return list_models(self.workspace.models)

    def info(self, name: str) -> Any:
        for info in self.models():
            if info.name == name:
                return info
        raise ModelNotFound(name)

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
            if cached is None:
                try:
                    cached = load_predictor(info, _device(self.device))
                except (CheckpointError, ValueError, KeyError, RuntimeError, OSError) as e:
                    raise ModelError(f"model {name!r} cannot be loaded: {e}") from None
                with self._lock:
                    for key in [k for k in self._predictors if k[0] == name]:
                        del self._predictors[key]
                    self._predictors[(name, stamp)] = cached
        return cached, stamp

    # ---- whole runs ---------------------------------------------------------------------

    def run_predictions(self, model: str, entry: OpenRun) -> Ready | Pending:
        """Ready (N, 20) predictions, or Pending with progress (the work is queued or running).

        A Pending with `error` set means the computation failed; asking again retries.
        """
        predictor, stamp = self.predictor(model)
        state = entry.label_state()
        key = (model, stamp, entry.run.run_id, state.digest)
        with self._lock:
            ready = self._ready.get(key)
            if ready is not None:
                self._ready.move_to_end(key)
                return ready
            pending = self._pending.get(key)
            if pending is not None and pending.error is None:
                return pending
            pending = self._pending[key] = Pending()
        self._pool.submit(self._compute, key, predictor, entry, state.behavioral, pending)
        return pending

    def wait(self, model: str, entry: OpenRun, timeout: float = 120.0) -> Ready:
        """Block until the run's predictions are ready (benchmarks, export); raises ModelError."""
        import time

        deadline = time.monotonic() + timeout
        while True:
            result = self.run_predictions(model, entry)
            if isinstance(result, Ready):
                return result
            if result.error is not None:
                raise ModelError(result.error)
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"predictions of {model} for {entry.name} not ready in {timeout} s"
                )
            time.sleep(0.05)

    def _cache_file(self, key: tuple[str, ...]) -> Path:
        model, stamp, run_id, digest = key
        return self.workspace.cache / "predictions" / f"{model}-{stamp}" / f"{run_id}-{digest}.npy"

    def _compute(
        self,
        key: tuple[str, ...],
        predictor: Any,
        entry: OpenRun,
        behavioral: np.ndarray,
        pending: Pending,
    ) -> None:
        try:
            path = self._cache_file(key)
            values = _load_npy(path, len(entry.run))
            if values is None:
                values = predict_run(
                    predictor,
                    entry.path,
                    behavioral,
                    self.batch,
                    progress=lambda f: setattr(pending, "progress", f),
                )
                _save_npy(path, values)
        except Exception as e:  # noqa: BLE001 - any failure becomes the job's reason, never a 500
            pending.error = f"predicting {entry.name} with {key[0]} failed: {type(e).__name__}: {e}"
            return
        with self._lock:
            self._ready[key] = Ready(values)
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

        x = torch.empty((1, 12, 94, 168))  # (1, 12, 94, 168)
        MomentImages(entry.run).write(frame, x[0])
        modes = torch.tensor([int(state.behavioral[frame])])
        try:
            return predictor(x, modes)[0].numpy()  # (20,)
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


def predict_run(
    predictor: Any,
    run_path: Path,
    behavioral: np.ndarray,
    batch: int,
    progress: Callable[[float], None] | None = None,
) -> np.ndarray:
    """(N, 20) float32 predictions for every frame of a run, `batch` moments per forward pass.

    The run is opened afresh (its own HDF5 handle), and moments are built in order so each
    decodes only its two new frames.
    """
    import torch

    from multinet.moment_images import MomentImages
    from multinet.runs import Run

    with Run(run_path) as run:
        n = len(run)
        images = MomentImages(run)
        out = np.empty((n, OUTPUTS), np.float32)
        x = torch.empty((batch, 12, 94, 168))  # (B, 12, 94, 168), reused
        modes = torch.as_tensor(behavioral.astype(np.int64))  # (N,)
        for start in range(0, n, batch):
            stop = min(start + batch, n)
            for j, t in enumerate(range(start, stop)):
                images.write(t, x[j])
            out[start:stop] = predictor(x[: stop - start], modes[start:stop]).numpy()  # (b, 20)
            if progress is not None:
                progress(stop / n)
    return out


def _load_npy(path: Path, n: int) -> np.ndarray | None:
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    return values if values.shape == (n, OUTPUTS) else None


def _save_npy(path: Path, values: np.ndarray) -> None:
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
