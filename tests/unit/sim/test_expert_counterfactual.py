"""The experts' own mode counterfactual: from one recorded state every mode's expert drives on
with the same noise and lag, so one mode asked twice gives one answer, and direct and furtive
(a slow creep along the boundary against the direct cruise) end well apart at step 10."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multinet.counterfactual import run_sensitivity
from multinet.runs import Run
from multinet.sim import World, drive_expert
from multinet.sim.expert_counterfactual import ExpertCounterfactualError, expert_mode_values
from multinet.trajectory import run_geometry


def test_direct_and_furtive_experts_end_apart_and_one_mode_agrees_with_itself(
        tmp_path: Path) -> None:
    path = drive_expert(World.generate(5, "day"), 0, seconds=8, out_path=tmp_path / "r.h5",
                        seed=3, jpeg_quality=40)
    frames = np.arange(60, 200, 10)  # once the car is up to speed
    values = expert_mode_values(path, ["direct", "furtive", "direct"], frames)
    assert values.shape == (len(frames), 3, 20) and np.isfinite(values).all()
    assert np.array_equal(values[:, 0], values[:, 2])
    with Run(path) as r:
        metres = run_sensitivity(values[:, :2], ["direct", "furtive"], run_geometry(r)).pair_m
    assert np.median(metres) > 0.2, metres.ravel()
    # follow needs a lead car, which a direct run does not record: NaN, not a made-up lead
    assert np.isnan(expert_mode_values(path, ["follow"], frames[:2])).all()


def test_a_run_without_the_simulators_state_is_refused(tmp_path: Path) -> None:
    from multinet.runs import RunWriter

    path = tmp_path / "plain.h5"
    with RunWriter(path, height=94, width=168) as w:
        for i in range(15):
            img = np.zeros((94, 168, 3), np.uint8)
            w.append(img, img, timestamp=i / 30, steer=0.5, motor=0.6, behavioral=0,
                     operation=0)
    with pytest.raises(ExpertCounterfactualError, match="not a simulated run"):
        expert_mode_values(path, ["direct"], np.array([1]))
