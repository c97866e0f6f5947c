"""Simulated human experts, one per behavioral mode, with human imperfections.

Every expert picks a lateral offset to aim for and a speed, then steers by pure pursuit to a
point a speed-dependent distance ahead on the path. What differs by mode is the aim:

- direct keeps near the centre (with a slow wander), steers around obstacles, slows in curves;
- follow aims at the lead car and holds a gap of about 2 m by modulating its speed;
- furtive creeps about 0.3 m from a shrub boundary and speeds up where there is none, keeping
  to the path edge on its side until it finds one.

Imperfections: commands reach the car after a reaction lag (0.15-0.25 s, a queue of frames),
and steer and speed carry smooth noise (Ornstein-Uhlenbeck, about a second of correlation),
scaled by `noise` (default `EXPERT_NOISE`, small: what the driver does next should be mostly
visible, or no camera can learn it; docs/SIMULATOR.md gives the privileged reference's ratio).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from multinet.modes import BehavioralMode
from multinet.sim.vehicle import DT, LeadCar, Vehicle, avoid_obstacles
from multinet.sim.world import World
from multinet.trajectory import CarParams, speed_to_motor, wheel_angle_to_steer

FOLLOW_GAP_M = 2.0  # the gap the follow expert keeps to the lead car, along the path
FURTIVE_CLEARANCE_M = 0.3  # from the car's side to the shrub boundary
EXPERT_NOISE = 0.35  # default scale of the experts' noise (1.0: steer sigma 0.02, speed 0.12 m/s)
STEER_SIGMA, SPEED_SIGMA_MS, WANDER_M = 0.02, 0.12, 0.12  # the noise at scale 1.0
OPEN_AHEAD_M = 6.0  # direct: no shrubs this far ahead on either side is an open stretch


@dataclass
class Smooth:
    """Ornstein-Uhlenbeck noise: smooth, mean-reverting, standard deviation `sigma`."""

    sigma: float
    tau_s: float
    rng: np.random.Generator
    value: float = 0.0

    def step(self, dt: float = DT) -> float:
        a = math.exp(-dt / self.tau_s)
        self.value = a * self.value + self.sigma * math.sqrt(1 - a * a) * float(self.rng.normal())
        return self.value


@dataclass
class Aim:
    """What an expert wants now: a lateral offset on the path and a speed."""

    lat: float
    speed: float


@dataclass
class Expert:
    """A simulated person driving in one behavioral mode; `command` -> (steer, motor)."""

    world: World
    mode: BehavioralMode
    rng: np.random.Generator
    car: CarParams = field(default_factory=CarParams)
    lag_s: float | None = None
    noise: float = EXPERT_NOISE  # scales the smooth noise; 0: a perfect (but lagging) driver
    side: int = -1  # furtive: which boundary it hugs, -1 right, +1 left

    def __post_init__(self) -> None:
        lag = self.lag_s if self.lag_s is not None else float(self.rng.uniform(0.15, 0.25))
        self._queue: deque[tuple[float, float]] = deque([(0.5, 0.5)] * max(0, round(lag / DT)))
        self._steer_noise = Smooth(STEER_SIGMA * self.noise, 0.8, self.rng)
        self._speed_noise = Smooth(SPEED_SIGMA_MS * self.noise, 1.5, self.rng)
        self._wander = Smooth(WANDER_M * self.noise, 3.0, self.rng)
        self.cruise = float(self.rng.uniform(2.2, 2.6))  # direct's speed between shrubs
        self.open_cruise = float(self.rng.uniform(3.4, 4.0))  # and on open ground

    def aim(self, vehicle: Vehicle, lead: LeadCar | None) -> Aim:
        s, lat, _ = self.world.locate(*vehicle.pose[:2])
        if self.mode == BehavioralMode.FOLLOW and lead is not None:
            return self._aim_follow(s, lead)
        if self.mode == BehavioralMode.FURTIVE:
            return self._aim_furtive(s, lat)
        return self._aim_direct(s)

    def _aim_direct(self, s: float) -> Aim:
        target = avoid_obstacles(self.world, s, self._wander.value, self.car.width_m / 2)
        kappa = self.world.max_curvature(s, 4.0)
        cruise = self.open_cruise if self._open_ahead(s) else self.cruise
        speed = min(cruise, math.sqrt(1.2 / max(kappa, 1e-3)))  # 1.2 m/s^2 sideways at most
        if target != self._wander.value:
            speed *= 0.7  # passing an obstacle
        return Aim(target, speed)

    def _open_ahead(self, s: float) -> bool:
        """No shrub boundary on either side for OPEN_AHEAD_M ahead: room to speed up."""
        idx = self.world.index_at(s + np.arange(0.0, OPEN_AHEAD_M, 0.5))
        return not np.isfinite(self.world.shrub_edge[idx]).any()

    def _aim_follow(self, s: float, lead: LeadCar) -> Aim:
        gap = (lead.s - s) % self.world.length
        speed = min(max(lead.speed + 0.9 * (gap - FOLLOW_GAP_M), 0.0), 3.5)
        target = avoid_obstacles(self.world, s, lead.lat, self.car.width_m / 2)
        return Aim(target, speed)

    def _aim_furtive(self, s: float, lat: float) -> Aim:
        w = self.world
        idx = w.index_at(s + np.arange(0.0, 3.0, 0.25))
        edges = w.shrub_edge[idx]  # (12, 2) left, right boundary ahead
        col = 0 if self.side > 0 else 1
        if not np.isfinite(edges[:, col]).any() and np.isfinite(edges[:, 1 - col]).any():
            self.side = -self.side  # the boundary is on the other side: go there
            col = 1 - col
        edge = edges[:, col]
        half = self.car.width_m / 2
        if np.isfinite(edge).any():
            e = float(np.nanmean(edge))
            target = e - self.side * (FURTIVE_CLEARANCE_M + half)
            speed = 0.75
        else:  # no boundary: hurry along the path edge on this side until one appears
            target = self.side * (w.half_width_at(s) - 0.35)
            speed = 2.3
        return Aim(avoid_obstacles(w, s, target, half), speed)

    def ideal(self, vehicle: Vehicle, lead: LeadCar | None) -> tuple[float, float]:
        """Steer and motor with no lag and no noise, by pure pursuit of the aim."""
        aim = self.aim(vehicle, lead)
        s, _, _ = self.world.locate(*vehicle.pose[:2])
        look = max(0.9, 0.55 * max(vehicle.speed, 0.0) + 0.5)
        tx, ty = self.world.point_at(s + look, aim.lat)
        x, y, yaw = vehicle.pose
        dx, dy = tx - x, ty - y
        fx, fy = math.cos(yaw) * dx + math.sin(yaw) * dy, math.cos(yaw) * dy - math.sin(yaw) * dx
        kappa = 2 * fy / max(fx * fx + fy * fy, 1e-6)
        angle = math.atan(kappa * self.car.wheelbase_m)
        return float(wheel_angle_to_steer(angle, self.car)), float(
            speed_to_motor(aim.speed, self.car)
        )

    def command(self, vehicle: Vehicle, lead: LeadCar | None) -> tuple[float, float]:
        """What the person's hands do now: the ideal command from a moment ago, plus noise."""
        self._wander.step()
        steer, motor = self.ideal(vehicle, lead)
        steer += self._steer_noise.step()
        motor += float(speed_to_motor(self._speed_noise.step(), self.car)) - 0.5
        self._queue.append((min(max(steer, 0.0), 1.0), min(max(motor, 0.0), 1.0)))
        return self._queue.popleft()


__all__ = ["EXPERT_NOISE", "FOLLOW_GAP_M", "FURTIVE_CLEARANCE_M", "Aim", "Expert", "Smooth"]
