"""Drives: experts that differ by mode, runs that validate and repeat to the byte, and a safety
driver whose corrections give the autonomy a hand count gives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multinet.modes import BehavioralMode, OperationMode, autonomy_percent
from multinet.runs import Run
from multinet.sim import (
    ConstantPolicy,
    NoisyExpertPolicy,
    PolicyError,
    World,
    drive_autonomous,
    drive_expert,
    simulate,
)
from multinet.trajectory import CameraParams, CarParams
from multinet.validate import validate

SMALL = CameraParams(width=84, height=47)  # quicker frames where the pixels do not matter


@pytest.fixture(scope="module")
def world() -> World:
    return World.generate(0)


def _stats(world: World, mode: BehavioralMode) -> tuple[float, float]:
    t = simulate(world, mode, seconds=25, seed=1, start_s=30.0).arrays()
    return float(t["speed"].mean()), float(np.abs(t["lat"]).mean())


def test_modes_differ_measurably_on_the_same_stretch(world: World) -> None:
    direct, follow, furtive = (_stats(world, m) for m in BehavioralMode)
    assert direct[1] < 0.3  # direct keeps near the centre
    assert furtive[0] < 0.6 * direct[0]  # furtive creeps
    assert furtive[1] > direct[1] + 0.4  # close to the shrubs, far from the centre
    t = simulate(world, BehavioralMode.FOLLOW, seconds=25, seed=1, start_s=30.0).arrays()
    gap = np.linalg.norm(t["lead"] - t["pose"][:, :2], axis=1)
    assert 1.5 < gap.mean() < 2.6 and gap.min() > 0.8  # keeps about 2 m
    assert abs(follow[0] - direct[0]) > 0.3


def test_expert_stays_on_the_path(world: World) -> None:
    for mode in BehavioralMode:
        t = simulate(world, mode, seconds=20, seed=2).arrays()
        hw = world.half_width[world.index_at(t["s"])]
        assert (np.abs(t["lat"]) < hw + 0.05).all(), mode


def test_same_seed_same_bytes_and_the_run_validates(world: World, tmp_path: Path) -> None:
    a = drive_expert(world, BehavioralMode.FOLLOW, seconds=1.5, out_path=tmp_path / "a.h5", seed=7)
    b = drive_expert(world, BehavioralMode.FOLLOW, seconds=1.5, out_path=tmp_path / "b.h5", seed=7)
    assert a.read_bytes() == b.read_bytes()
    assert validate(a) == []
    with Run(a) as r:
        assert len(r) == 45 and (r.operation == OperationMode.EXPERT).all()
        assert (r.behavioral == BehavioralMode.FOLLOW).all()
        assert CarParams.from_attrs(r.attrs["car"]) == CarParams()
        assert CameraParams.from_attrs(r.attrs["camera"]) == CameraParams()
        assert r.attrs["condition"] == "day" and r.attrs["world_seed"] == 0
        assert r.dataset("world/centerline").shape == (len(world.centerline), 2)
        assert r.dataset("world/half_width").shape == (len(world.centerline),)
        assert (
            r.dataset("world/shrubs").shape[1] == 3 and r.dataset("world/obstacles").shape[1] == 4
        )
        assert r.dataset("sim/pose").shape == (45, 3)
        assert np.isfinite(r.dataset("sim/lead")).all()  # follow mode has a lead car
    c = drive_expert(world, 0, seconds=0.5, out_path=tmp_path / "c.h5", seed=8, camera=SMALL)
    with Run(c) as r:
        assert np.isnan(r.dataset("sim/lead")).all()  # no lead car outside follow mode


def _nearest_offset(centre: np.ndarray, half_width: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """How far beyond the path edge each point is, by brute force from the stored geometry."""
    d = np.linalg.norm(centre[None, :, :] - xy[:, None, :], axis=2)  # (N, M)
    k = d.argmin(axis=1)
    return d[np.arange(len(xy)), k] - half_width[k]


def test_policy_steering_off_the_path_is_corrected_and_autonomy_is_the_hand_count(
    world: World, tmp_path: Path
) -> None:
    path = drive_autonomous(
        world,
        ConstantPolicy(steer=0.42, motor=0.62),
        BehavioralMode.DIRECT,
        seconds=12,
        out_path=tmp_path / "auto.h5",
        seed=3,
        start_s=20.0,  # a stretch with no obstacle ahead: the takeovers are for leaving the path
        camera=SMALL,
    )
    assert validate(path) == []
    with Run(path) as r:
        op, steer, t = r.operation, r.steer, r.timestamps
        takeovers = r.attrs["takeovers"]
        beyond = _nearest_offset(
            r.dataset("world/centerline"),
            r.dataset("world/half_width"),
            r.dataset("sim/pose")[:, :2],
        )
        summary = r.summary()
    assert len(takeovers) >= 2  # it drifts off, is brought back, drifts off again
    corrected = 0
    for i in range(len(op)):  # the hand count
        if op[i] == OperationMode.CORRECTIONAL:
            corrected += 1
        else:
            assert op[i] == OperationMode.AUTONOMOUS and steer[i] == pytest.approx(0.42)  # policy
    assert 0 < corrected < len(op)
    by_hand = (1 - corrected / len(op)) * 100
    assert autonomy_percent(op, t) == pytest.approx(by_hand)
    assert summary.autonomy == pytest.approx(by_hand)
    starts = [f["frame"] for f in takeovers]
    assert [s.start for s in summary.corrections] == starts
    # the car had left the path (or was about to hit something) where the person took over
    off = [f for f in takeovers if f["reason"] == "off path"]
    assert off and all(beyond[f["frame"]] > 0.05 for f in off)
    assert beyond.max() < 0.8  # and it was brought back before it went far


def test_a_good_policy_is_never_corrected(world: World, tmp_path: Path) -> None:
    path = drive_autonomous(
        world,
        NoisyExpertPolicy(drift=0.0, seed=1),
        BehavioralMode.DIRECT,
        seconds=8,
        out_path=tmp_path / "good.h5",
        seed=4,
        camera=SMALL,
    )
    with Run(path) as r:
        assert (r.operation == OperationMode.AUTONOMOUS).all() and r.summary().autonomy == 100.0


def test_a_policy_returning_the_wrong_shape_is_a_clear_error(world: World, tmp_path: Path) -> None:
    with pytest.raises(PolicyError, match="20 finite numbers"):
        drive_autonomous(
            world, lambda x, m: [0.5] * 5, 0, seconds=0.2, out_path=tmp_path / "x.h5", camera=SMALL
        )
    assert not (tmp_path / "x.h5").exists()


def test_a_car_that_stands_still_is_taken_over_as_stalled(world: World, tmp_path: Path) -> None:
    """Standing still is never dangerous, yet it is not driving: it must not score 100 %."""
    path = drive_autonomous(
        world, ConstantPolicy(steer=0.5, motor=0.5), BehavioralMode.DIRECT, seconds=6,
        out_path=tmp_path / "stop.h5", seed=0, start_s=0.0, camera=SMALL,
    )
    with Run(path) as r:
        reasons = [f["reason"] for f in r.attrs["takeovers"]]
        autonomy = r.summary().autonomy
    assert reasons and reasons[0] == "stalled"
    assert autonomy is not None and autonomy < 90  # 2 s still, then at least 1 s corrected
