"""SteppedDrive: the frame-at-a-time drive behind drive_autonomous and live sessions. A person's
override wins over the safety driver and the policy, is logged as a takeover, and a behavioral
mode switched mid-drive brings (or removes) the lead car."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.modes import BehavioralMode, OperationMode
from multinet.sim import ConstantPolicy, SteppedDrive, World
from multinet.sim.drive import PERSON_TOOK_OVER
from multinet.trajectory import CameraParams

SMALL = CameraParams(width=84, height=47)


@pytest.fixture(scope="module")
def world() -> World:
    return World.generate(0)


def test_person_overrides_the_policy_and_is_a_takeover(world: World) -> None:
    drive = SteppedDrive(world, ConstantPolicy(0.5, 0.6), BehavioralMode.DIRECT, seed=0,
                         start_s=10.0, camera=SMALL, predict_always=True)
    ops, takeovers = [], []
    for i in range(30):
        person = (0.2, 0.55) if 10 <= i < 20 else None
        t = drive.step(person)
        ops.append(t.operation)
        takeovers.append(t.takeover)
        assert t.left.shape == (47, 84, 3) and t.prediction is not None
        if person is not None:
            assert (t.steer, t.motor) == person
    ops = np.array(ops)
    assert (ops[10:20] == OperationMode.CORRECTIONAL).all()
    auto = OperationMode.AUTONOMOUS
    assert (ops[:10] == auto).all() and (ops[20:] == auto).all()
    assert takeovers[10] == PERSON_TOOK_OVER and takeovers.count(PERSON_TOOK_OVER) == 1
    assert drive.takeover_attrs() == [{"frame": 10, "reason": PERSON_TOOK_OVER}]


def test_person_as_expert_is_no_takeover_and_policy_not_asked(world: World) -> None:
    drive = SteppedDrive(world, ConstantPolicy(0.5, 0.6), BehavioralMode.DIRECT, seed=0,
                         camera=SMALL)
    t = drive.step((0.5, 0.6), person_operation=OperationMode.EXPERT)
    assert t.operation == OperationMode.EXPERT and t.takeover is None and t.prediction is None


def test_safety_driver_corrects_unless_disabled(world: World) -> None:
    for use_safety, expect_correction in ((True, True), (False, False)):
        drive = SteppedDrive(world, ConstantPolicy(0.0, 0.75), BehavioralMode.DIRECT, seed=1,
                             start_s=5.0, camera=SMALL, use_safety=use_safety)
        ops = [drive.step().operation for _ in range(90)]
        assert (OperationMode.CORRECTIONAL in ops) == expect_correction


def test_switching_to_follow_brings_a_lead_car_and_back(world: World) -> None:
    drive = SteppedDrive(world, ConstantPolicy(0.5, 0.6), BehavioralMode.DIRECT, seed=0,
                         camera=SMALL)
    assert drive.step().lead is None
    drive.set_mode(BehavioralMode.FOLLOW)
    t = drive.step()
    assert t.behavioral == BehavioralMode.FOLLOW and t.lead is not None
    drive.set_mode(BehavioralMode.FURTIVE)
    t = drive.step()
    assert t.behavioral == BehavioralMode.FURTIVE and t.lead is None
