"""The server's worker: chunks nearest the focus first, a seek reorders them, background work
waits for asked-for work, and the values are predict_run's whatever the order."""

from __future__ import annotations

import threading

import numpy as np
import torch

from multinet.checkpoints import Predictor
from multinet.nets import NetConfig, build_net
from multinet.predict import predict_run
from viewer.prediction_queue import CHUNK, PredictionQueue, RunJob

N = 10 * CHUNK


def _predictor() -> Predictor:
    torch.manual_seed(0)
    return Predictor("m", "multinet", {0: build_net(NetConfig())}, ["direct", "follow", "furtive"])


def _job(path, predict, done=None, **kw) -> RunJob:  # noqa: ANN001
    return RunJob(("m", "s", str(path), kw.pop("tag", "d")), predict, path, np.zeros(N, np.int64),
                  on_done=done or (lambda v: None), on_fail=lambda e: (_ for _ in ()).throw(e),
                  **kw)


def test_chunks_nearest_the_focus_first_and_a_seek_reorders_them(make_run) -> None:
    path = make_run(n=N)
    predict = _predictor()
    job = _job(path, predict, focus=6 * CHUNK + 2)
    job.step()
    assert np.flatnonzero(job.done).tolist() == list(range(6 * CHUNK, 7 * CHUNK))
    job.focus = 3  # a seek to the start
    job.step()
    assert job.done[:CHUNK].all() and job.done.sum() == 2 * CHUNK
    while not job.finished:
        job.step()
    job.close()
    whole = predict_run(predict, path, np.zeros(N, np.int64), batch=64)
    np.testing.assert_allclose(job.values, whole, atol=1e-5)  # one path, any order


def test_background_work_waits_for_asked_for_work(make_run) -> None:
    path = make_run(n=N)
    predict = _predictor()
    finished = threading.Event()
    seen: dict[str, float] = {}
    queue = PredictionQueue()
    try:
        background = queue.submit(_job(path, predict, tag="bg", interactive=False))
        asked = _job(path, predict, tag="asked",
                     done=lambda v: (seen.setdefault("bg", background.progress), finished.set()))
        queue.submit(asked)
        assert finished.wait(120)
        # the background job had at most the chunk it was on when the asked-for one came
        assert seen["bg"] <= 2 * CHUNK / N, seen
    finally:
        queue.stop()


def test_asking_again_raises_a_background_job_to_interactive(make_run) -> None:
    path = make_run(n=N)
    queue = PredictionQueue()
    queue.stop()  # no worker: only the bookkeeping
    job = queue.submit(_job(path, _predictor(), interactive=False))
    queue.focus(job.key, 77)
    assert job.interactive and job.focus == 77
