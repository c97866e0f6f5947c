"""An expert run that switches behavioral mode mid-run, as a person with the remote does."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from multinet.modes import BehavioralMode
from multinet.sim import World, drive_expert


def test_a_run_switches_mode_half_way_and_the_lead_car_comes_with_follow(tmp_path: Path) -> None:
    out = drive_expert(World.generate(3), BehavioralMode.DIRECT, seconds=2.0,
                       out_path=tmp_path / "switch.h5", seed=1,
                       switches=[(1.0, BehavioralMode.FOLLOW)])
    with h5py.File(out, "r") as f:
        modes = np.asarray(f["mode/behavioral"])
        lead = np.asarray(f["sim/lead"])
    assert modes.tolist() == [int(BehavioralMode.DIRECT)] * 30 + [int(BehavioralMode.FOLLOW)] * 30
    assert np.isnan(lead[:30]).all() and np.isfinite(lead[30:]).all()
