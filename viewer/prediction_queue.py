"""Whole-run predictions in chunks, nearest the playhead first: the server's one worker.

A 900-frame run takes 7-25 s to predict on two CPU cores; a person looks at the frames around
the playhead. So a run is predicted in chunks of `CHUNK` moments, and the worker always takes
the chunk nearest the focus (the window the page last asked for) of the run asked for most
recently; a seek moves the focus and so reorders what is left. Background work (runs and
models a person opens often, precomputed before they ask) only gets the worker when no asked-for
run has chunks left, one chunk at a time, so it delays an interactive request by one chunk
(a fraction of a second) at most.

Each chunk is `multinet.predict.predict_span`, the step `predict_run` is made of: the values are
the same whatever the order.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from multinet.moment_images import MomentImages
from multinet.predict import OUTPUTS, predict_span
from multinet.runs import Run

CHUNK = 16  # moments per step: ~0.1-0.5 s of work, so a seek is served within one step
IDLE_WAIT = 2.0  # seconds between asks for background work when there is none


@dataclass
class RunJob:
    """One run's prediction in progress: what is done so far and where the page looks."""

    key: tuple[str, ...]
    predict: Callable[..., Any]
    run_path: Path
    modes: np.ndarray  # (N,) the model's mode index per frame
    on_done: Callable[[np.ndarray], None]
    on_fail: Callable[[BaseException], None]
    interactive: bool = True
    focus: int = 0
    chunk: int = CHUNK  # moments per step
    asked: float = field(default_factory=time.monotonic)

    def __post_init__(self) -> None:
        n = len(self.modes)
        self.values = np.full((n, OUTPUTS), np.nan, np.float32)  # (N, 20); NaN: not yet
        self.done = np.zeros(n, bool)  # (N,) frames predicted
        starts = np.arange(0, n, max(1, self.chunk))
        self._chunks = [(int(a), int(min(a + self.chunk, n))) for a in starts]
        self._left = set(range(len(self._chunks)))
        self._run: Run | None = None
        self._images: MomentImages | None = None

    @property
    def progress(self) -> float:
        return float(self.done.mean()) if self.done.size else 1.0

    @property
    def finished(self) -> bool:
        return not self._left

    def next_chunk(self) -> int:
        """The chunk left whose middle is nearest the focus."""
        mid = {c: (a + b) / 2 for c, (a, b) in enumerate(self._chunks) if c in self._left}
        return min(mid, key=lambda c: (abs(mid[c] - self.focus), c))

    def step(self) -> None:
        """Predict one chunk (the run stays open between steps, closed when done)."""
        if self._run is None:
            self._run = Run(self.run_path)
            self._images = MomentImages(self._run)
        c = self.next_chunk()
        a, b = self._chunks[c]
        self.values[a:b] = predict_span(self.predict, self._images, self.modes, a, b)
        self.done[a:b] = True
        self._left.discard(c)

    def close(self) -> None:
        if self._run is not None:
            self._run.close()
            self._run = None


class PredictionQueue:
    """One worker thread taking chunks by priority: asked-for runs first (most recent ask
    first, nearest its focus), background runs when none is left."""

    def __init__(self, idle: Callable[[], None] | None = None) -> None:
        self._jobs: dict[tuple[str, ...], RunJob] = {}
        self._cond = threading.Condition()
        self._idle = idle  # asked, off the lock, for background work when the queue is empty
        self._stopped = False
        self._thread = threading.Thread(target=self._work, name="predict", daemon=True)
        self._thread.start()

    def submit(self, job: RunJob) -> RunJob:
        """Queue a job; a job already queued under the key is kept (and raised to
        interactive when this one is)."""
        with self._cond:
            known = self._jobs.get(job.key)
            if known is not None:
                if job.interactive:
                    known.interactive, known.focus, known.asked = True, job.focus, job.asked
                self._cond.notify()
                return known
            self._jobs[job.key] = job
            self._cond.notify()
            return job

    def get(self, key: tuple[str, ...]) -> RunJob | None:
        with self._cond:
            return self._jobs.get(key)

    def focus(self, key: tuple[str, ...], frame: int) -> None:
        """The page looks at `frame` of this run now: its chunks there come first."""
        with self._cond:
            job = self._jobs.get(key)
            if job is not None:
                job.focus, job.asked, job.interactive = frame, time.monotonic(), True
                self._cond.notify()

    def busy(self) -> bool:
        with self._cond:
            return bool(self._jobs)

    def _pick(self) -> RunJob | None:
        jobs = list(self._jobs.values())
        asked = [j for j in jobs if j.interactive]
        if asked:
            return max(asked, key=lambda j: j.asked)
        return jobs[0] if jobs else None

    def _work(self) -> None:
        while True:
            with self._cond:
                job = self._pick()
                if job is None and not self._stopped:
                    idle = self._idle
                else:
                    idle = None
                if self._stopped:
                    return
            if job is None:
                if idle is not None:
                    idle()  # may submit background work
                with self._cond:
                    if not self._jobs and not self._stopped:
                        self._cond.wait(IDLE_WAIT)
                continue
            self._advance(job)

    def _advance(self, job: RunJob) -> None:
        try:
            job.step()
            if not job.finished:
                return
            job.close()
            job.on_done(job.values)
        except BaseException as e:  # noqa: BLE001 - reported as the job's failure, never lost
            job.close()
            job.on_fail(e)
        with self._cond:
            self._jobs.pop(job.key, None)

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        self._thread.join(timeout=5)
        for job in list(self._jobs.values()):
            job.close()


__all__ = ["CHUNK", "PredictionQueue", "RunJob"]
