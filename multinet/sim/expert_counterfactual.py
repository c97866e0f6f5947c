"""What the experts themselves would do in another behavioral mode, from the same moment.

A model's mode sensitivity (`multinet.counterfactual`) asks how far apart its modes take the car
at the 10th step. This is the same question put to the simulated people who made the labels:
from the car's recorded state at frame t of a simulated run (pose and speed, `sim/pose`,
`sim/speed`; the world rebuilt from its seed), each mode's expert drives on for the moment's
frames, and its commands at t+1 .. t+10 are that mode's 20 values. The paths and distances are
then `multinet.counterfactual`'s, the model's own code, so the two figures are one measure.

So that the modes differ by what each person aims at and nothing else: every mode's expert gets
the same noise (one seed per frame) and the same reaction lag, and its lag queue starts full of
its own ideal command at t, as if it had been driving in that mode already (a person who just
pressed the remote would still be carrying out the old mode's commands for the lag, 0.15-0.25
s, which the recorded labels never show). Furtive hugs the boundary on the side the car is on.
Follow needs the lead car, which only follow runs record; at frames without one it is NaN.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from multinet.modes import BehavioralMode, parse_behavioral
from multinet.moments import N_STEPS
from multinet.sim.experts import EXPERT_NOISE, Expert
from multinet.sim.vehicle import DT, LeadCar, Vehicle
from multinet.sim.world import World
from multinet.trajectory import CarParams

__all__ = ["ExpertCounterfactualError", "expert_mode_values"]


class ExpertCounterfactualError(ValueError):
    """A run the experts cannot be replayed on: not simulated, or without its sim state."""


def expert_mode_values(run_path: Path, modes: Sequence[str], frames: np.ndarray, *,
                       noise: float = EXPERT_NOISE, seed: int = 0) -> np.ndarray:
    """(N, M, 20) each mode's expert's next 10 steer then 10 motor values at `frames`."""
    from multinet.runs import Run

    with Run(run_path) as r:
        attrs = dict(r.attrs)
        pose, speed, lead = (r.dataset(f"sim/{k}") for k in ("pose", "speed", "lead"))
        if "world_seed" not in attrs or pose is None or speed is None or lead is None:
            raise ExpertCounterfactualError(f"{Path(run_path).name} is not a simulated run")
        pose, speed, lead = (np.asarray(a, np.float64) for a in (pose, speed, lead))
        car = CarParams.from_attrs(attrs["car"]) if isinstance(attrs.get("car"), dict) \
            else CarParams()
    world = World.generate(int(attrs["world_seed"]), str(attrs.get("condition", "day")))
    wanted = [parse_behavioral(m) for m in modes]
    out = np.full((len(frames), len(wanted), 2 * N_STEPS), np.nan)
    for n, t in enumerate(np.asarray(frames, np.int64)):
        for k, mode in enumerate(wanted):
            lead_xy = lead[t] if mode == BehavioralMode.FOLLOW else None
            if lead_xy is not None and not np.isfinite(lead_xy).all():
                continue  # no lead car recorded here: follow has nothing to follow
            out[n, k] = _drive_on(world, car, pose[t], speed[t], lead_xy, mode,
                                  np.random.default_rng([seed, int(t)]), noise)
    return out


def _drive_on(world: World, car: CarParams, pose: np.ndarray, speed: float,
              lead_xy: np.ndarray | None, mode: BehavioralMode, rng: np.random.Generator,
              noise: float) -> np.ndarray:
    """One mode's expert from one state: its commands at the next N_STEPS frames."""
    vehicle = Vehicle(car, np.array([*pose, speed], np.float64))
    s, lat, _ = world.locate(*pose[:2])
    lead = None
    if lead_xy is not None:
        lead_s, lead_lat, _ = world.locate(*lead_xy)
        lead = LeadCar(world, rng, s=lead_s, lat=lead_lat)
    expert = Expert(world, mode, rng, car=car, noise=noise, side=1 if lat > 0 else -1)
    expert._queue = deque([expert.ideal(vehicle, lead)] * len(expert._queue))
    values = []
    for _ in range(N_STEPS + 1):  # the command at t, then the moment's t+1 .. t+10
        steer, motor = expert.command(vehicle, lead)
        values.append((steer, motor))
        vehicle.step(steer, motor, DT)
        if lead is not None:
            lead.step(world.locate(*vehicle.pose[:2])[0])
    v = np.asarray(values[1:])  # (10, 2)
    return np.concatenate([v[:, 0], v[:, 1]])
