"""The live model: checkpoints loaded once, whole-run predictions computed off the request path.

A request for a run's predictions never waits on the network: the first one queues the run on a
background thread and gets "computing" with the progress; later ones get the cached result. The
cache key is (model, a digest of the checkpoint files' bytes, the run's content digest, a digest
of the effective behavioral modes and exclusions), since the mode is an input and exclusions
move the split: relabelling a run makes new predictions, undoing finds the old ones again. The
values themselves (the queue's job and `WORKSPACE/.cache/predictions/`, atomic) are keyed by the
modes alone: an exclusion rescores them, it does not predict again, and a restarted server does
not recompute. A single moment is cheap (about 10 ms) and is computed on the spot.

What a prediction means is `multinet.predict`'s: the run's labels reach the model through its
mode map, prediction k of moment t belongs to frame t + (k+1) * stride, and the per-frame
errors and split are the ones `multinet-view evaluate` scores. A failed computation is kept
(with its reason) under the same key, so polling does not redo the failing work; a new
checkpoint file or a label edit makes a new key and a new try.

Progressive: a run is predicted in chunks (`viewer.prediction_queue`), nearest the frame the
page last asked about first, so the playhead's neighbourhood is drawn while the rest fills in;
`Pending.window` hands out the frames done so far. The runs and models a person opens most are
precomputed when the worker is idle. The engine is fp32 PyTorch or, once the model's int8 file
passed its gate against fp32 (`viewer.int8_gate`), onnxruntime int8; either way the values are
`multinet.predict`'s, and a (model files, run, labels) computed by one engine is kept.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from multinet.predict import RunPrediction
from multinet.safe_open import open_regular
from viewer.int8_gate import Engine, Int8Gates
from viewer.prediction_queue import CHUNK, PredictionQueue, RunJob
from viewer.store import OpenRun, RunStore
from viewer.workspace import Workspace

MEMORY_CACHE = 16  # whole-run prediction arrays kept in memory (a 10,000-frame run: 800 kB)
FAILURES = 256  # failed (model, run) keys remembered
OPENS = 8  # runs and models whose opens are counted for precomputing (least recent dropped)
PRECOMPUTE = (3, 2)  # the most-opened runs x models precomputed when the worker is idle


class ModelNotFound(KeyError):
    def __str__(self) -> str:
        return f"no model named {self.args[0]!r} in the workspace's models/"


class ModelError(ValueError):
    """A model that cannot be loaded or cannot predict for this run; the message says why."""


@dataclass
class Pending:
    """Queued or running: the job's progress and, for `window`, the frames done so far.

    Work that is not a prediction job (counterfactuals, viewer/counterfactuals.py) has no job
    and sets `progress` itself.
    """

    job: RunJob | None = None
    fraction: float = 0.0  # the progress of work without a job

    @property
    def progress(self) -> float:
        return self.fraction if self.job is None else self.job.progress

    @progress.setter
    def progress(self, value: float) -> None:
        self.fraction = value

    def window(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """(values (k, 20), done (k,)) of frames start..stop-1 (clipped to the run)."""
        if self.job is None:
            return np.zeros((0, 20), np.float32), np.zeros(0, bool)
        return self.job.values[start:stop].copy(), self.job.done[start:stop].copy()


@dataclass(frozen=True)
class Failed:
    """A whole-run prediction that failed: 422 when the model cannot predict this run (its modes,
    its file), 500 for anything else; reported as is until the model or the labels change."""

    reason: str
    status: int = 422


Ready = RunPrediction  # a model's predictions of a run, aligned and scored (multinet.predict)


_DIGESTS: dict[tuple[str, int, int, int, int], str] = {}  # a file's stat -> its bytes' digest
_DIGESTS_LOCK = threading.Lock()


def _file_digest(path: Path) -> str:
    """sha256 of a checkpoint file's bytes, hashed once per file version in this process.

    The memo's key holds the inode and ctime, which no copy keeps (cp -p and tar keep name,
    size and mtime): a file replaced by other bytes is hashed again. A checkpoint is a few MB,
    about 5 ms to hash.
    """
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns)
    with _DIGESTS_LOCK:
        known = _DIGESTS.get(key)
    if known is None:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        known = h.hexdigest()
        with _DIGESTS_LOCK:
            _DIGESTS[key] = known
    return known


def _stamp(paths: list[Path]) -> str:
    """The model files' stamp in cache keys: their names and a digest of their bytes.

    Caches on disk (predictions, counterfactuals, int8 gates) travel with a copied workspace;
    keyed by content they are used only for the checkpoint bytes they were computed from.
    """
    h = hashlib.sha256()
    for p in paths:
        h.update(f"{p.name}:{_file_digest(p)};".encode())
    return h.hexdigest()[:16]


class LiveModels:
    """Models of a workspace, their predictors, and a per-(model, run) prediction cache."""

    def __init__(
        self, workspace: Workspace, store: RunStore, *, batch: int = 64, device: str = "auto",
        int8: bool = True, int8_tolerance: Any = None,
    ) -> None:
        self.workspace, self.store, self.batch = workspace, store, batch
        self.device = device
        self._lock = threading.Lock()
        self._predictors: dict[tuple[str, str], Any] = {}
        self._load_locks: dict[str, threading.Lock] = {}
        self._ready: OrderedDict[tuple[str, ...], Ready] = OrderedDict()
        self._failed: OrderedDict[tuple[str, ...], Failed] = OrderedDict()
        self._listing: tuple[tuple, list[Any]] | None = None
        self._load_failures: dict[tuple[str, str], str] = {}  # (model, files' stamp) -> why
        self._opens: dict[str, OrderedDict[str, int]] = {"run": OrderedDict(),
                                                         "model": OrderedDict()}
        # int8 only where the CPU predicts: a GPU runs fp32 (bf16 autocast in training) faster
        self.gates = Int8Gates(workspace, enabled=int8 and _device(device) == "cpu",
                               tolerance=int8_tolerance)
        self.queue = PredictionQueue(idle=self._precompute)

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

    def backend(self, name: str) -> tuple[Any, str, Engine]:
        """What predicts for the model now: (the callable, the files' stamp, its Engine).

        The fp32 Predictor, or the int8 OnnxPredictor once its gate passed; asking starts the
        gate (in the background) the first time for these files.
        """
        predictor, stamp = self.predictor(name)
        info = self.info(name)
        engine, session = self.gates.engine(info, stamp, self._moment_config(info))
        return (session if session is not None else predictor), stamp, engine

    def engine(self, info: Any) -> Engine | None:
        """The model card's engine: which path predicts and why (starts nothing)."""
        if info.error is not None:
            return None
        try:
            return self.gates.peek(info, _stamp(info.paths))
        except OSError:
            return None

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

    def run_predictions(self, model: str, entry: OpenRun, focus: int | None = None, *,
                        interactive: bool = True) -> Ready | Pending | Failed:
        """Ready predictions, Pending (queued or running; its window so far), or Failed (why).

        `focus`: the frame the page looks at; its chunks are predicted first. A failure stays
        the answer for this (model files, run, labels) until one changes. `interactive=False`
        is the background's own ask: lowest priority, not counted as an open.
        """
        predict, stamp, _ = self.backend(model)
        state = entry.label_state()
        key = (model, stamp, entry.run.content_digest, state.digest)
        values_key = (model, stamp, entry.run.content_digest, state.modes_digest)
        with self._lock:
            ready = self._ready.get(key)
            if ready is not None:
                self._ready.move_to_end(key)
            known = ready or self._failed.get(key)
        if known is not None:
            if ready is not None and interactive:
                self._opened(model, entry.name)
            return known
        job = self.queue.get(values_key)
        if job is not None:
            if interactive:
                self.queue.focus(values_key, job.focus if focus is None else focus)
            return Pending(job)
        try:
            modes = self.model_modes(model, entry, state.behavioral)
            config = self._moment_config(self.info(model))
        except ModelError as e:
            return self._fail(key, Failed(str(e), 422))
        values = load_npy(self._cache_file(values_key), (len(entry.run), 20))
        if values is not None:  # computed before (this server or an earlier one)
            return self._finish(key, entry, values, state.behavioral, config, save=False)
        if interactive:
            self._opened(model, entry.name)
        job = RunJob(values_key, predict, entry.path, modes, interactive=interactive,
                     focus=0 if focus is None else focus, chunk=min(self.batch, CHUNK),
                     on_done=lambda v: self._finish(key, entry, v, state.behavioral, config),
                     on_fail=lambda e: self._failure(key, entry, e))
        return Pending(self.queue.submit(job))

    def _finish(self, key: tuple[str, ...], entry: OpenRun, values: np.ndarray,
                behavioral: np.ndarray, config: Any, *, save: bool = True) -> Ready | Failed:
        try:
            ready = RunPrediction.of(values, entry.path, behavioral, config)
        except Exception as e:  # noqa: BLE001 - kept as the key's failure
            return self._failure(key, entry, e)
        if save:
            save_npy(self._cache_file(key[:3] + (entry.label_state().modes_digest,)), values)
        with self._lock:
            self._ready[key] = ready
            while len(self._ready) > MEMORY_CACHE:
                self._ready.popitem(last=False)
        return ready

    def _failure(self, key: tuple[str, ...], entry: OpenRun, e: BaseException) -> Failed:
        from multinet.moments import MomentError
        from multinet.predict import PredictionError

        if isinstance(e, (PredictionError, MomentError, ValueError)):  # the model cannot do it
            return self._fail(key, Failed(f"predicting {entry.name} with {key[0]}: {e}", 422))
        reason = f"predicting {entry.name} with {key[0]} failed: {type(e).__name__}: {e}"
        return self._fail(key, Failed(reason, 500))

    # ---- precomputing what is opened most ---------------------------------------------

    def _opened(self, model: str, run: str) -> None:
        with self._lock:
            for kind, name in (("run", run), ("model", model)):
                counts = self._opens[kind]
                counts[name] = counts.pop(name, 0) + 1
                while len(counts) > OPENS:
                    counts.popitem(last=False)

    def most_opened(self) -> list[tuple[str, str]]:
        """(model, run) pairs to precompute: the most-opened runs x the most-opened models."""
        with self._lock:
            runs = sorted(self._opens["run"].items(), key=lambda kv: -kv[1])[: PRECOMPUTE[0]]
            models = sorted(self._opens["model"].items(), key=lambda kv: -kv[1])[: PRECOMPUTE[1]]
        pairs = [(m, r, nr * nm) for r, nr in runs for m, nm in models]
        return [(m, r) for m, r, _ in sorted(pairs, key=lambda p: -p[2])]

    def _precompute(self) -> None:
        """The worker is idle: queue the first most-opened (model, run) not computed yet."""
        for model, run in self.most_opened():
            try:
                entry = self.store.get(run)
                _, stamp, _ = self.backend(model)
                state = entry.label_state()
                key = (model, stamp, entry.run.content_digest, state.digest)
                with self._lock:
                    known = key in self._ready or key in self._failed
                if known or self._cache_file(key[:3] + (state.modes_digest,)).exists():
                    continue
                if isinstance(self.run_predictions(model, entry, interactive=False), Pending):
                    return
            except Exception:  # noqa: BLE001, S112 - a run or model gone since: skip it
                continue

    def _fail(self, key: tuple[str, ...], failed: Failed) -> Failed:
        with self._lock:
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

    def _cache_file(self, values_key: tuple[str, ...]) -> Path:
        """The values on disk: keyed by the modes alone, as exclusions do not change them."""
        model, stamp, run_digest, modes_digest = values_key
        folder = self.workspace.cache / "predictions" / f"{model}-{stamp}"
        return folder / f"{run_digest}-{modes_digest}.npy"

    # ---- one moment ---------------------------------------------------------------------

    def moment(self, model: str, entry: OpenRun, frame: int) -> np.ndarray:
        """(20,) prediction at one frame: from the cache when the run is done, else computed now."""
        predictor, stamp, _ = self.backend(model)
        state = entry.label_state()
        with self._lock:
            ready = self._ready.get((model, stamp, entry.run.content_digest, state.digest))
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
        self.queue.stop()
        self.gates.stop()


def _device(name: str) -> str:
    """`auto` is the GPU when there is one: a whole run then takes seconds, not a minute."""
    if name != "auto":
        return name
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def load_npy(path: Path, shape: tuple[int, ...]) -> np.ndarray | None:
    """A cached array of this shape, or None (absent, unreadable, or of another shape)."""
    try:
        with open_regular(path, "prediction cache") as fh:  # a FIFO would block the worker
            values = np.load(fh, allow_pickle=False)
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
