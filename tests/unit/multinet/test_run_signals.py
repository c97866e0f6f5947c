"""A run's optional signals (multinet/run_signals.py) read as untrusted data: the recorded speed
where it is one finite m/s value per frame, else None, never an error; and a mis-shaped dataset
is not even read (a declared 40 GB speed costs nothing)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from multinet.run_signals import optional_signal, recorded_speed
from multinet.runs import Run

N = 12


def _with(make_run: Callable[..., Path], edit: Callable[[h5py.File], None]) -> Path:
    path = make_run(n=N)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def test_the_simulator_s_speed_is_read_in_m_per_s(make_run: Callable[..., Path]) -> None:
    speed = np.linspace(0, 2, N, dtype=np.float32)
    path = _with(make_run, lambda f: f.create_dataset("sim/speed", data=speed).attrs.create(
        "units", "m/s"))
    with Run(path) as run:
        got = recorded_speed(run)
    assert got is not None and got.dtype == np.float64
    np.testing.assert_allclose(got, speed)


def test_a_declared_huge_speed_is_no_speed_and_is_not_read(
        make_run: Callable[..., Path]) -> None:
    path = _with(make_run, lambda f: f.create_dataset("sim/speed", shape=(10**10,), dtype="f4",
                                                      chunks=(4096,)))
    with Run(path) as run:
        with pytest.raises(ValueError, match="more than"):  # read whole, it is refused ...
            run.dataset("sim/speed")
        assert recorded_speed(run) is None  # ... asked for (N,), it is not read at all


def test_the_lead_car_keeps_its_nan_marks(make_run: Callable[..., Path]) -> None:
    lead = np.full((N, 2), np.nan)
    lead[3:6] = 1.0
    path = _with(make_run, lambda f: f.create_dataset("sim/lead", data=lead))
    with Run(path) as run:
        got = optional_signal(run, "sim/lead", (N, 2))
        assert got is not None and int(np.isnan(got[:, 0]).sum()) == N - 3
        assert optional_signal(run, "sim/lead", (N, 3)) is None
