"""The simulated safety driver: watches the network drive, takes over, drives back, hands back.

This is how the paper measured autonomy in closed loop: a person walks behind the car and
corrects it when it goes wrong. What "wrong" means depends on the behavioral mode, because a
car that drives well in one mode drives badly in another (docs/CLOSED_LOOP.md, "Safety rules"):

- every mode: the car leaves the path, turns the wrong way, has an obstacle, a shrub or the
  lead car within its stopping distance, or stands still (stalled);
- follow: the gap to the lead car stays below or above the follow expert's band for more than
  a moment, or the lead car is lost;
- furtive: the car drives faster than the furtive expert's band near a shrub edge, or keeps
  far from an edge where one is within reach, each for more than a moment.

A takeover (operation mode correctional, driven by the mode's expert) lasts until the car is
back in the mode's band: every rule above holds at this instant, the car's centre is on the path
and it heads along it, and at least `min_correction_s` has passed. That hand-back rule is the
same in every mode. Each takeover is logged with its reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from multinet.modes import BehavioralMode
from multinet.sim.experts import FURTIVE_CLEARANCE_M
from multinet.sim.vehicle import DT, LeadCar, Vehicle, avoid_obstacles
from multinet.sim.world import World
from multinet.trajectory import CarParams, steer_to_wheel_angle

# The rules' constants, named as docs/CLOSED_LOOP.md names them. The follow and furtive bands
# are the experts' (multinet.sim.experts): follow holds a 2 m gap, furtive creeps at 0.75 m/s
# about 0.3 m from a shrub boundary; each band is the expert's value plus its noise.
MOMENT_S = 1.0  # "for more than a moment": a band rule fires after this long outside the band
# (its clock starts once the car has first moved: a drive starts standing, wherever it starts)
OFF_PATH_M = 0.1  # the car's centre this far beyond the path edge
WRONG_WAY_RAD = 1.2  # heading this far from the path's
STOP_DECEL_MPS2 = 3.0  # braking a person can count on: stopping distance = v^2 / (2 a) ...
STOP_REACTION_S = 0.15  # ... plus the person's reaction, v * t ...
STOP_MARGIN_M = 0.12  # ... plus a margin, from the car's front
FOLLOW_GAP_MIN_M = 1.0  # follow: the gap along the path the expert's band starts at
FOLLOW_GAP_MAX_M = 3.5  # ... and ends at
LOST_GAP_M = 5.0  # follow: the lead car is lost beyond this gap (at once)
FURTIVE_NEAR_EDGE_M = 1.0  # furtive: the car's side this close to a shrub edge is "near" it
FURTIVE_MAX_SPEED_MPS = 1.25  # furtive: faster than this near an edge is outside the band
FURTIVE_FAR_EDGE_M = 0.9  # furtive: the car's side farther than this from the nearest edge ...
FURTIVE_SETTLE_M = 2.0  # ... where an edge lines the path from this far behind the car ...
FURTIVE_AHEAD_M = 1.0  # ... to this far ahead of it, its lane free of obstacles (within reach),
FURTIVE_CLOSING_MPS = 0.15  # ... unless the car closes on it at least this fast sideways
STALL_SPEED_MPS = 0.15  # standing still (a person behind it would push it on) ...
STALL_S = 2.0  # ... this long: stalled (else a car that never moves scores 100 %)
MIN_CORRECTION_S = 1.0  # a correction lasts at least this long
BACK_HEADING_RAD = 0.25  # hand back only heading this close to the path's


@dataclass(frozen=True)
class SafetyConfig:
    """When the safety driver steps in and when it hands back; defaults: the named constants."""

    moment_s: float = MOMENT_S
    off_path_m: float = OFF_PATH_M
    wrong_way_rad: float = WRONG_WAY_RAD
    stop_decel_mps2: float = STOP_DECEL_MPS2
    stop_reaction_s: float = STOP_REACTION_S
    stop_margin_m: float = STOP_MARGIN_M
    follow_gap_min_m: float = FOLLOW_GAP_MIN_M
    follow_gap_max_m: float = FOLLOW_GAP_MAX_M
    lost_gap_m: float = LOST_GAP_M
    furtive_near_edge_m: float = FURTIVE_NEAR_EDGE_M
    furtive_max_speed_mps: float = FURTIVE_MAX_SPEED_MPS
    furtive_far_edge_m: float = FURTIVE_FAR_EDGE_M
    furtive_settle_m: float = FURTIVE_SETTLE_M
    furtive_ahead_m: float = FURTIVE_AHEAD_M
    furtive_closing_mps: float = FURTIVE_CLOSING_MPS
    stall_speed_mps: float = STALL_SPEED_MPS
    stall_s: float = STALL_S
    min_correction_s: float = MIN_CORRECTION_S
    back_heading_rad: float = BACK_HEADING_RAD

    def __post_init__(self) -> None:
        for name in ("moment_s", "stop_decel_mps2", "lost_gap_m", "min_correction_s", "stall_s",
                     "furtive_max_speed_mps", "furtive_far_edge_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SafetyConfig.{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.follow_gap_min_m < self.follow_gap_max_m < self.lost_gap_m:
            raise ValueError("SafetyConfig needs 0 <= follow_gap_min_m < follow_gap_max_m "
                             "< lost_gap_m")

    def stopping_distance(self, speed: float) -> float:
        """Metres from the car's front a person needs to stop from `speed` m/s."""
        v = max(speed, 0.0)
        return self.stop_margin_m + v * self.stop_reaction_s + v * v / (2 * self.stop_decel_mps2)


def _angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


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
        self._outside: dict[str, float] = {}  # band rule -> seconds outside its band so far
        self._moved = False  # has the car driven off yet (band clocks start then)

    # --- the rules -----------------------------------------------------------------------

    def danger(self, vehicle: Vehicle, lead: LeadCar | None) -> str | None:
        """A rule that holds at once (no moment's grace), or None: why a person grabs now."""
        x, y, yaw = vehicle.pose
        s, lat, _ = self.world.locate(x, y)
        if abs(lat) > self.world.half_width_at(s) + self.config.off_path_m:
            return "off path"
        if abs(_angle(yaw - self.world.heading_at(s))) > self.config.wrong_way_rad:
            return "wrong way"
        reach = self.car.length_m / 2 + self.config.stopping_distance(vehicle.speed)
        if self._ahead(vehicle, self._obj_xy, self._obj_r, reach):
            return "obstacle within stopping distance"
        if lead is not None:
            lead_xy = np.array([lead.pose[:2]])
            # the lead car moves on while we brake: its stopping distance is the closing speed's
            closing = vehicle.speed - lead.speed
            reach = self.car.length_m / 2 + self.config.stopping_distance(closing)
            if self._ahead(vehicle, lead_xy, np.array([self.car.length_m / 2]), reach):
                return "lead car within stopping distance"
            if self.follow_gap(vehicle, lead) > self.config.lost_gap_m:
                return "lost the lead car"
        return None

    def outside_band(self, vehicle: Vehicle, lead: LeadCar | None) -> list[str]:
        """The mode's band rules the car breaks at this instant (each fires after a moment)."""
        c, out = self.config, []
        if self.mode == BehavioralMode.FOLLOW and lead is not None:
            gap = self.follow_gap(vehicle, lead)
            if gap < c.follow_gap_min_m:
                out.append("gap below the follow band")
            elif gap > c.follow_gap_max_m:
                out.append("gap above the follow band")
        if self.mode == BehavioralMode.FURTIVE:
            edge = self.nearest_edge(vehicle)
            if edge is not None:
                distance, closing, blocked = edge
                if distance < c.furtive_near_edge_m and vehicle.speed > c.furtive_max_speed_mps:
                    out.append("too fast near an edge")
                if (distance > c.furtive_far_edge_m and closing < c.furtive_closing_mps
                        and not blocked):
                    out.append("far from the edge")
        return out

    def follow_gap(self, vehicle: Vehicle, lead: LeadCar) -> float:
        """Metres along the path from our car to the lead car; negative once our car has passed
        it (a gap taken modulo the loop would call that car hundreds of metres behind: lost)."""
        s, _, _ = self.world.locate(*vehicle.pose[:2])
        half = self.world.length / 2
        return (lead.s - s + half) % self.world.length - half

    def nearest_edge(self, vehicle: Vehicle) -> tuple[float, float, bool] | None:
        """The nearest shrub edge within reach: (metres from the car's side to it, m/s the car
        closes on it sideways, whether an obstacle blocks the lane along it); None where none.

        Within reach: the edge lines the path from `furtive_settle_m` behind the car to
        `furtive_ahead_m` ahead (the furtive expert has had room to get over to it). The lane
        along it is blocked where the experts' own obstacle rule (`avoid_obstacles`) would move
        a car aiming there aside.
        """
        x, y, yaw = vehicle.pose
        s, lat, _ = self.world.locate(x, y)
        w, c = self.world, self.config
        window = w.index_at(s + np.arange(-c.furtive_settle_m, c.furtive_ahead_m + 1e-9, 0.25))
        now = int(w.index_at(s))
        half = self.car.width_m / 2
        lateral = vehicle.speed * math.sin(_angle(yaw - w.heading_at(s)))  # m/s to the left
        best: tuple[float, float, bool] | None = None
        for col, sign in ((0, 1.0), (1, -1.0)):  # left edge (positive lat), right (negative)
            if not np.isfinite(w.shrub_edge[window, col]).all():
                continue
            edge = float(w.shrub_edge[now, col])
            lane = edge - sign * (FURTIVE_CLEARANCE_M + half)
            blocked = avoid_obstacles(w, s, lane, half) != lane
            found = (sign * edge - (sign * lat + half), sign * lateral, blocked)
            if best is None or found[0] < best[0]:
                best = found
        return best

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

    # --- taking over and handing back ----------------------------------------------------

    def in_band(self, vehicle: Vehicle, lead: LeadCar | None) -> bool:
        """Back in the mode's band: no rule broken now, its centre on the path, heading along it
        (the furtive expert's side may hang over the path edge beside the shrubs)."""
        x, y, yaw = vehicle.pose
        s, lat, _ = self.world.locate(x, y)
        if abs(lat) > self.world.half_width_at(s):
            return False
        if abs(_angle(yaw - self.world.heading_at(s))) > self.config.back_heading_rad:
            return False
        return self.danger(vehicle, lead) is None and not self.outside_band(vehicle, lead)

    def safe(self, vehicle: Vehicle, lead: LeadCar | None) -> bool:
        """The hand-back test (kept under its old name): `in_band`."""
        return self.in_band(vehicle, lead)

    def _band_reason(self, vehicle: Vehicle, lead: LeadCar | None) -> str | None:
        """A band rule broken for longer than a moment; timers reset when back in the band."""
        self._moved = self._moved or vehicle.speed > self.config.stall_speed_mps
        broken = set(self.outside_band(vehicle, lead)) if self._moved else set()
        self._outside = {k: self._outside.get(k, 0.0) + DT for k in broken}
        return next((k for k, t in self._outside.items() if t > self.config.moment_s), None)

    def update(self, frame: int, vehicle: Vehicle, lead: LeadCar | None) -> bool:
        """True while the person drives this frame; records a takeover when one starts."""
        if self.correcting:
            self._since += DT
            if self._since >= self.config.min_correction_s and self.in_band(vehicle, lead):
                self.correcting = False
                self._outside = {}
            return self.correcting
        reason = self.danger(vehicle, lead) or self._band_reason(vehicle, lead)
        stalled = abs(vehicle.speed) < self.config.stall_speed_mps
        self._stalled = self._stalled + DT if stalled else 0.0
        if reason is None and self._stalled >= self.config.stall_s:
            reason = "stalled"
        if reason is not None:
            self.correcting, self._since, self._stalled = True, 0.0, 0.0
            self._outside = {}
            self.takeovers.append((frame, reason))
        return self.correcting


__all__ = [
    "BACK_HEADING_RAD",
    "FOLLOW_GAP_MAX_M",
    "FOLLOW_GAP_MIN_M",
    "FURTIVE_AHEAD_M",
    "FURTIVE_CLOSING_MPS",
    "FURTIVE_FAR_EDGE_M",
    "FURTIVE_MAX_SPEED_MPS",
    "FURTIVE_NEAR_EDGE_M",
    "FURTIVE_SETTLE_M",
    "LOST_GAP_M",
    "MIN_CORRECTION_S",
    "MOMENT_S",
    "OFF_PATH_M",
    "STALL_S",
    "STALL_SPEED_MPS",
    "STOP_DECEL_MPS2",
    "STOP_MARGIN_M",
    "STOP_REACTION_S",
    "WRONG_WAY_RAD",
    "SafetyConfig",
    "SafetyDriver",
]
