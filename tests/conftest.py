"""Shared fixtures: real run files, written by the real writer, in temporary folders."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from multinet.runs import RunWriter

# In parallel workers (pytest-xdist, `-n 3`) there are more processes than a 2-core machine has
# cores: one torch thread each, for them and the servers and CLIs they start (inherited), else
# idle OpenMP threads spin on cores another worker needs. Before torch loads.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def known_frame(i: int, camera: int, height: int = 94, width: int = 168) -> np.ndarray:
    """A frame whose pixels encode (frame, camera), so tests can tell which frame they got.

    Flat colours survive JPEG almost exactly (within a few levels), unlike noise.
    """
    img = np.empty((height, width, 3), np.uint8)
    img[..., 0] = (i * 7) % 256
    img[..., 1] = 60 + 120 * camera
    img[..., 2] = (i * 3 + 40) % 256
    return img


@pytest.fixture
def make_run(tmp_path: Path) -> Callable[..., Path]:
    """Factory: make_run(n=..., name=..., behavioral=array, operation=array, ...) -> path.

    Defaults: 30 Hz, steer = frame/(n-1) ramp, motor 0.6, all direct and expert, raw frames
    unless encoding='jpeg'.
    """

    def _make(
        n: int = 60,
        name: str = "run.h5",
        folder: Path | None = None,
        behavioral: np.ndarray | None = None,
        operation: np.ndarray | None = None,
        steer: np.ndarray | None = None,
        motor: np.ndarray | None = None,
        timestamps: np.ndarray | None = None,
        encoding: str = "raw",
        height: int = 94,
        width: int = 168,
    ) -> Path:
        path = (folder or tmp_path) / name
        b = np.zeros(n, int) if behavioral is None else behavioral
        o = np.zeros(n, int) if operation is None else operation
        s = np.linspace(0, 1, n) if steer is None else steer
        m = np.full(n, 0.6) if motor is None else motor
        t = np.arange(n) / 30.0 if timestamps is None else timestamps
        with RunWriter(path, encoding=encoding, height=height, width=width, source="test") as w:
            for i in range(n):
                w.append(
                    known_frame(i, 0, height, width), known_frame(i, 1, height, width),
                    timestamp=float(t[i]), steer=float(s[i]), motor=float(m[i]),
                    behavioral=int(b[i]), operation=int(o[i]),
                )
        return path

    return _make


@pytest.hookimpl(trylast=True)  # after tests/browser/conftest.py has marked its tests slow
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """In parallel workers, files with a slow test first: the workers take a file at a time in
    this order, and a long file handed out last would run alone while the others sit idle."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    order = {id(item): i for i, item in enumerate(items)}
    items.sort(key=lambda item: (item.path not in slow_files, order[id(item)]))
