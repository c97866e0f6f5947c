"""The simulated safety driver: watches the network drive, takes over, drives back, hands back.

This is how the paper measured autonomy in closed loop: a person walks behind the car and
corrects it when it goes wrong. Here the person takes over (operation mode correctional) when
the car leaves the path or turns the wrong way, is about to hit a shrub, an obstacle or the
lead car, or (follow mode) loses the lead car, or stands still for `stall_s` (stalled); drives
as the mode's expert until the car is back near the path centre, heading along it, clear of
obstacles and (follow) at a sensible gap, for at least `min_correction_s`; then hands back.
Each takeover is logged with its reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from multinet.modes import BehavioralMode
from multinet.sim.vehicle import DT, LeadCar, Vehicle
from multinet.sim.world import World
from multinet.trajectory import CarParams, steer_to_wheel_angle


@dataclass(frozen=True)
class SafetyConfig:
    """When the safety driver steps in and when it hands back."""

    off_path_m: float = 0.1  # take over once the car's centre is this far beyond the path edge
    horizon_s: float = 0.45  # take over when something is less than this far ahead, in time
    lost_gap_m: float = 5.0  # follow: the lead car is lost beyond this gap
    min_correction_s: float = 1.0  # a correction lasts at least this long
    back_fraction: float = 0.6  # hand back once |offset| < this fraction of the half width
    back_heading_rad: float = 0.25  # and the heading is this close to the path's
    wrong_way_rad: float = 1.2  # take over when the car turns this far from the path's heading
    # a car that stands still is never in danger, yet it is not driving: a person behind it would
    # push it on, so standing still this long counts as a correction (else 0 m scores 100 %)
    stall_speed_mps: float = 0.15
    stall_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("horizon_s", "lost_gap_m", "min_correction_s", "back_fraction", "stall_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SafetyConfig.{name} must be positive, got {getattr(self, name)}")


@dataclass
class SafetyDriver:
    """Decides, frame by frame, whether the person or the network drives."""

    world: World
    mode: BehavioralMode
    car: CarParams = field(default_factory=CarParams)
    config: SafetyConfig = field(default_factory=SafetyConfig)
    correcting: bool = False
    takeovers: list[tuple[int, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        w = self.world
        self._obj_xy = np.concatenate([w.shrubs[:, :2], w.obstacles[:, :2]])
        self._obj_r = np.concatenate([w.shrubs[:, 2], 0.5 * w.obstacles[:, 2]])
        self._since = 0.0
        self._stalled = 0.0

    def danger(self, vehicle: Vehicle, lead: LeadCar | None, horizon_s: float) -> str | None:
        """Why a person would grab the controls now, or None when all is well."""
        x, y, yaw = vehicle.pose
        s, lat, _ = self.world.locate(x, y)
        hw = self.world.half_width_at(s)
        if abs(lat) > hw + self.config.off_path_m:
            return "off path"
        err = (yaw - self.world.heading_at(s) + math.pi) % (2 * math.pi) - math.pi
        if abs(err) > self.config.wrong_way_rad:
            return "wrong way"
        reach = 0.12 + self.car.length_m / 2 + max(vehicle.speed, 0.0) * horizon_s
        if self._ahead(vehicle, self._obj_xy, self._obj_r, reach):
            return "about to hit something"
        if lead is not None:
            lead_xy = np.array([lead.pose[:2]])
            if self._ahead(vehicle, lead_xy, np.array([self.car.length_m / 2]), reach):
                return "about to hit the lead car"
            gap = (lead.s - s) % self.world.length
            if gap > self.config.lost_gap_m:
                return "lost the lead car"
        return None

    def _ahead(self, vehicle: Vehicle, xy: np.ndarray, r: np.ndarray, reach: float) -> bool:
        """Does anything lie within reach along the arc the car steers, closer than its side?"""
        x, y, yaw = vehicle.pose
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = xy[:, 0] - x, xy[:, 1] - y
        fx, fy = c * dx + s * dy, c * dy - s * dx  # car frame
        near = (fx > -0.1) & (fx < reach + r) & (np.abs(fy) < reach + r)
        if not near.any():
            return False
        kappa = (
            math.tan(float(steer_to_wheel_angle(vehicle.steer, self.car))) / self.car.wheelbase_m
        )
        d = np.linspace(0.0, reach, 12)  # the arc ahead, sampled
        heading = kappa * d
        ax = np.where(abs(kappa) < 1e-6, d, np.sin(heading) / (kappa or 1.0))
        ay = np.where(abs(kappa) < 1e-6, 0.0, (1 - np.cos(heading)) / (kappa or 1.0))
        gap = np.hypot(fx[near, None] - ax[None, 1:], fy[near, None] - ay[None, 1:])  # (K, 11)
        return bool((gap < (r[near] + self.car.width_m / 2 + 0.03)[:, None]).any())

    def safe(self, vehicle: Vehicle, lead: LeadCar | None) -> bool:
        """Back near the centre, heading along the path, nothing close ahead, lead in reach."""
        x, y, yaw = vehicle.pose
        s, lat, _ = self.world.locate(x, y)
        hw = self.world.half_width_at(s)
        if abs(lat) > self.config.back_fraction * hw:
            return False
        err = (yaw - self.world.heading_at(s) + math.pi) % (2 * math.pi) - math.pi
        if abs(err) > self.config.back_heading_rad:
            return False
        if self.danger(vehicle, lead, 2 * self.config.horizon_s) is not None:
            return False
        if lead is not None:
            gap = (lead.s - s) % self.world.length
            return 1.0 <= gap <= 3.5
        return True

    def update(self, frame: int, vehicle: Vehicle, lead: LeadCar | None) -> bool:
        """True while the person drives this frame; records a takeover when one starts."""
        if self.correcting:
            self._since += DT
            if self._since >= self.config.min_correction_s and self.safe(vehicle, lead):
                self.correcting = False
            return self.correcting
        reason = self.danger(vehicle, lead, self.config.horizon_s)
        stalled = abs(vehicle.speed) < self.config.stall_speed_mps
        self._stalled = self._stalled + DT if stalled else 0.0
        if reason is None and self._stalled >= self.config.stall_s:
            reason = "stalled"
        if reason is not None:
            self.correcting, self._since, self._stalled = True, 0.0, 0.0
            self.takeovers.append((frame, reason))
        return self.correcting


__all__ = ["SafetyConfig", "SafetyDriver"]
