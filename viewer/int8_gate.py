"""Which engine predicts for a model: its int8 file when it passed the gate, else fp32, and why.

Per checkpoint stamp (the model files' names and a digest of their bytes), once: the model is
quantized, calibrated on the readable runs it trained on and gated
(`multinet.quantize.prepare_int8`) in a child process at the lowest CPU priority, so it never
slows what a person asked for. The result (gate.json, and model.int8.onnx when it passed) is
cached under `WORKSPACE/.cache/int8/<model>-<stamp>-<tolerance>/`, so a restarted server only
loads it. Until the result is in, and whenever it failed, fp32 PyTorch predicts; the model card
says which and why.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from viewer.workspace import Workspace

GATE_FILE = "gate.json"
MODEL_FILE = "model.int8.onnx"


@dataclass(frozen=True)
class Engine:
    """What predicts for a model now: "int8" or "fp32", and the reason in words."""

    path: str
    reason: str
    gate: dict | None = None  # the gate's figures, once it ran

    def public(self) -> dict:
        """As the API sends it: JSON has no NaN or infinity (a gate with no moments has no
        worst difference), so those are null."""
        return {"path": self.path, "reason": self.reason, "gate": _finite(self.gate)}


def _finite(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _gate_worker(server_pid: int) -> None:
    """The gate's worker starts at the lowest CPU priority, and dies with the server."""
    from viewer.parent_death import die_with_parent

    die_with_parent(server_pid)  # the server's group is not its own: it ends only itself
    try:
        os.nice(19)
    except OSError:
        pass


def _prepare(info: Any, runs: list[Path], config: Any, folder: Path,
             tolerance: Any) -> dict:
    """In the child: quantize, gate, write the cache; the gate's result as a dict."""
    import torch

    from multinet.quantize import GateResult, QuantizeError, prepare_int8, write_gate

    torch.set_num_threads(1)
    try:
        result = prepare_int8(info, own_runs(info, runs), config, folder / MODEL_FILE, tolerance)
    except (QuantizeError, ValueError, OSError, RuntimeError) as e:
        result = GateResult(False, f"int8 could not be prepared, fp32 predicts: {e}", 0, 0,
                            0.0, float("nan"))
    write_gate(folder / GATE_FILE, result)
    return result.to_dict()


def own_runs(info: Any, runs: list[Path]) -> list[Path]:
    """The readable runs the model trained on (its own split), else every readable run.

    A bad run in the workspace is skipped, not the gate's end; a run the model never saw does
    not decide its gate when the model's own runs are here.
    """
    from multinet.provenance import trained_runs
    from multinet.runs import readable_runs

    good, _ = readable_runs(runs)
    return trained_runs(info.meta, good) or good


class Int8Gates:
    """The int8 state of every model (per stamp): preparing, passed (a loaded session) or not."""

    def __init__(self, workspace: Workspace, *, enabled: bool = True,
                 tolerance: Any = None) -> None:
        self.workspace, self.enabled = workspace, enabled
        from multinet.quantize import GateTolerance

        self.tolerance = tolerance or GateTolerance()
        blob = json.dumps(asdict(self.tolerance), sort_keys=True).encode()
        self._tag = hashlib.sha1(blob).hexdigest()[:6]  # another tolerance, another verdict
        self._lock = threading.Lock()
        self._engines: dict[tuple[str, str], tuple[Engine, Any]] = {}
        self._running: dict[tuple[str, str], Future] = {}
        self._pool: ProcessPoolExecutor | None = None

    def folder(self, name: str, stamp: str) -> Path:
        return self.workspace.cache / "int8" / f"{name}-{stamp}-{self._tag}"

    def engine(self, info: Any, stamp: str, config: Any) -> tuple[Engine, Any]:
        """(Engine, the OnnxPredictor or None): int8 only once its gate passed."""
        if not self.enabled:
            return self.peek(info, stamp), None
        key = (info.name, stamp)
        with self._lock:
            known = self._engines.get(key)
            if known is not None:
                return known
        cached = self._load(info, stamp)
        if cached is not None:
            with self._lock:
                self._engines[key] = cached
            return cached
        self._start(info, stamp, config)
        return Engine("fp32", "int8 is being checked against fp32 on the validation split; "
                      "fp32 predicts meanwhile"), None

    def peek(self, info: Any, stamp: str) -> Engine:
        """The engine as the model card shows it, from what is known; starts nothing."""
        from multinet.quantize import read_gate

        if not self.enabled:
            return Engine("fp32", "int8 is off (serve --no-int8, or a GPU predicts): fp32 predicts")
        key = (info.name, stamp)
        with self._lock:
            known, running = self._engines.get(key), key in self._running
        if known is not None:
            return known[0]
        if running:
            return Engine("fp32", "int8 is being checked against fp32 on the validation split; "
                          "fp32 predicts meanwhile")
        result = read_gate(self.folder(info.name, stamp) / GATE_FILE)
        if result is not None:
            return Engine("int8" if result.passed else "fp32", result.reason, result.to_dict())
        return Engine("fp32", "int8 is not checked yet (it is, in the background, once the "
                      "model predicts a run): fp32 predicts")

    def _load(self, info: Any, stamp: str) -> tuple[Engine, Any] | None:
        from multinet.quantize import OnnxPredictor, QuantizeError, read_gate

        folder = self.folder(info.name, stamp)
        result = read_gate(folder / GATE_FILE)
        if result is None:
            return None
        if not result.passed:
            return Engine("fp32", result.reason, result.to_dict()), None
        try:
            session = OnnxPredictor(folder / MODEL_FILE, info.modes, name=info.name)
        except (QuantizeError, OSError, RuntimeError, ValueError) as e:
            return Engine("fp32", f"the int8 file passed its gate but does not load: {e}",
                          result.to_dict()), None
        return Engine("int8", result.reason, result.to_dict()), session

    def _start(self, info: Any, stamp: str, config: Any) -> None:
        key = (info.name, stamp)
        with self._lock:
            if key in self._running:
                return
            if self._pool is None:
                self._pool = ProcessPoolExecutor(1, mp_context=get_context("spawn"),
                                                 initializer=_gate_worker,
                                                 initargs=(os.getpid(),))
            runs = sorted(self.workspace.run_index().values())
            future = self._pool.submit(_prepare, info, runs, config,
                                       self.folder(info.name, stamp), self.tolerance)
            self._running[key] = future
        future.add_done_callback(lambda f: self._finished(key, f))

    def _finished(self, key: tuple[str, str], future: Future) -> None:
        with self._lock:
            self._running.pop(key, None)
            if future.cancelled() or future.exception() is not None:
                reason = f"int8 could not be prepared ({future.exception()!r}), fp32 predicts"
                self._engines[key] = (Engine("fp32", reason), None)

    def wait(self, timeout: float | None = None) -> None:
        """Block until every started preparation is done (tests, benchmarks)."""
        with self._lock:
            futures = list(self._running.values())
        for f in futures:
            f.exception(timeout=timeout)

    def stop(self) -> None:
        """End a preparation still running: the server must not wait minutes for it to exit
        (what it would have written is written atomically or not at all)."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is None:
            return
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)


__all__ = ["Engine", "Int8Gates"]
