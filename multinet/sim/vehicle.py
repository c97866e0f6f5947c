"""The simulated cars: ours (a kinematic bicycle, the one model in multinet.trajectory) and the
lead car that the follow mode follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from multinet.sim.world import World
from multinet.trajectory import CarParams, bicycle_step

FRAME_RATE = 30.0
DT = 1.0 / FRAME_RATE  # 33 ms, the paper's frame period


@dataclass
class Vehicle:
    """Our car: state (x, y, yaw, speed) in the world, stepped by steer and motor in [0, 1]."""

    car: CarParams = field(default_factory=CarParams)
    state: np.ndarray = field(default_factory=lambda: np.zeros(4))
    steer: float = 0.5  # the last steer applied, so others can predict where the car goes

    @staticmethod
    def on_path(
        world: World, s: float, lat: float = 0.0, speed: float = 0.0, car: CarParams | None = None
    ) -> Vehicle:
        """A car standing on the path at arc length s, facing along it."""
        x, y = world.point_at(s, lat)
        return Vehicle(car or CarParams(), np.array([x, y, world.heading_at(s), speed]))

    def step(self, steer: float, motor: float, dt: float = DT) -> None:
        self.state = bicycle_step(self.state, steer, motor, car=self.car, dt=dt)
        self.steer = float(steer)

    @property
    def pose(self) -> tuple[float, float, float]:
        return float(self.state[0]), float(self.state[1]), float(self.state[2])

    @property
    def speed(self) -> float:
        return float(self.state[3])


@dataclass
class LeadCar:
    """A car driving the path ahead at a varying speed, steering around obstacles.

    Its speed follows random targets held for 2-6 s: a cruise of 0.6-3.0 m/s, and one time in
    five a stop of 1-3 s (so follow's motor swings from standing to hurrying). It waits a
    little when the car behind falls far back, as a person driving a lead car would.
    """

    world: World
    rng: np.random.Generator
    s: float
    lat: float = 0.0
    speed: float = 1.5
    _target: float = 1.5
    _until: float = 0.0
    t: float = 0.0

    STOP_SHARE = 0.2  # of the speed changes, the share that are stops

    def step(self, follower_s: float | None, dt: float = DT) -> None:
        self.t += dt
        if self.t >= self._until:
            if self.rng.random() < self.STOP_SHARE:
                self._target = 0.0
                self._until = self.t + float(self.rng.uniform(1.0, 3.0))
            else:
                self._target = float(self.rng.uniform(0.6, 3.0))
                self._until = self.t + float(self.rng.uniform(2.0, 6.0))
        target = self._target
        if follower_s is not None:
            gap = (self.s - follower_s) % self.world.length
            target *= min(max(1.5 - gap / 6.0, 0.2), 1.0)  # wait for the follower
        self.speed += (target - self.speed) * (1 - math.exp(-dt / 0.6))
        self.s = (self.s + self.speed * dt) % self.world.length
        goal = avoid_obstacles(self.world, self.s, 0.0, 0.16)
        self.lat += (goal - self.lat) * (1 - math.exp(-dt / 0.5))

    @property
    def pose(self) -> tuple[float, float, float]:
        x, y = self.world.point_at(self.s, self.lat)
        return float(x), float(y), self.world.heading_at(self.s)


def avoid_obstacles(
    world: World, s: float, lat: float, half_width: float, ahead: float = 7.0, behind: float = 0.5
) -> float:
    """The lateral offset to aim for, for a car at arc length s, moved aside for an obstacle.

    An obstacle less than `ahead` metres in front of the car (or `behind` metres behind it)
    pushes the target to whichever side of it leaves more room on the path, by the obstacle's
    radius, the car's half width and 0.2 m.
    """
    for j in world.obstacles_between(s - behind, s + ahead):
        o_lat, size = world.obstacle_lat[j], world.obstacles[j, 2]
        clear = 0.5 * size + half_width + 0.25
        if abs(lat - o_lat) >= clear:
            continue
        hw = world.half_width_at(world.obstacle_s[j])
        room_left, room_right = hw - (o_lat + clear), (o_lat - clear) + hw
        lat = o_lat + clear if room_left >= room_right else o_lat - clear
    return lat


__all__ = ["DT", "FRAME_RATE", "LeadCar", "Vehicle", "avoid_obstacles"]
