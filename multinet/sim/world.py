"""The synthetic world: a winding path with shrubs, obstacles and conditions, made from a seed.

The path is a closed loop (a star-shaped curve r(theta) built from random harmonics), so a drive
of any length stays on it and never meets itself. Along it alternate stretches lined with
shrubs (on the left, the right or both sides) and stretches of open ground; cones and boxes
stand on the path. Everything the experts, the safety driver and the renderer ask of the world
(where a point is relative to the path, the shrub boundary at some distance along it) is
answered from precomputed arrays, so a query costs microseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy import ndimage

Lighting = Literal["day", "evening", "night"]
Ground = Literal["dry", "wet", "mud"]
Surface = Literal["sidewalk", "trail"]
LIGHTINGS: tuple[str, ...] = ("day", "evening", "night")
GROUNDS: tuple[str, ...] = ("dry", "wet", "mud")
CONE, BOX = 0, 1  # obstacle kinds, column 3 of `obstacles`
DS = 0.1  # metres between centreline samples
GRID_RES = 0.25  # metres per cell of the nearest-sample grid


class WorldError(ValueError):
    """A world that cannot be made as asked (bad condition name, bad size)."""


@dataclass(frozen=True)
class Condition:
    """Lighting and ground; written as a run's `condition` attribute, e.g. 'night-wet'."""

    lighting: Lighting = "day"
    ground: Ground = "dry"

    @property
    def name(self) -> str:
        return self.lighting if self.ground == "dry" else f"{self.lighting}-{self.ground}"

    @staticmethod
    def parse(text: str) -> Condition:
        """'day', 'evening', 'night', optionally '-wet' or '-mud'; 'wet' alone means 'day-wet'."""
        parts = text.strip().lower().replace("muddy", "mud").split("-")
        lighting = next((p for p in parts if p in LIGHTINGS), "day")
        ground = next((p for p in parts if p in GROUNDS), "dry")
        if any(p not in LIGHTINGS + GROUNDS for p in parts) or not text.strip():
            raise WorldError(
                f"unknown condition {text!r}; use a lighting ({', '.join(LIGHTINGS)}) "
                f"optionally followed by -wet or -mud, e.g. 'night-wet'"
            )
        return Condition(lighting, ground)  # type: ignore[arg-type]


@dataclass
class World:
    """A generated world. Arrays are in metres, in the world frame (x east, y north).

    centerline (M, 2), tangent (M, 2), normal (M, 2) pointing left, s (M,) arc length,
    half_width (M,), curvature (M,) positive to the left; shrubs (K, 3) x, y, radius and
    shrub_height (K,); obstacles (J, 4) x, y, size, kind with obstacle_s, obstacle_lat (J,);
    shrub_edge (M, 2): lateral offset of the shrub boundary on the left (positive) and right
    (negative) side at each sample, NaN where that side is open.
    """

    seed: int
    condition: Condition
    surface: Surface
    centerline: np.ndarray
    half_width: np.ndarray
    shrubs: np.ndarray
    shrub_height: np.ndarray
    obstacles: np.ndarray
    shrub_edge: np.ndarray
    tangent: np.ndarray = field(init=False)
    normal: np.ndarray = field(init=False)
    s: np.ndarray = field(init=False)
    curvature: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = self.centerline
        d = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)  # central differences on a loop
        self.tangent = d / np.linalg.norm(d, axis=1, keepdims=True)
        self.normal = np.stack([-self.tangent[:, 1], self.tangent[:, 0]], axis=1)
        self.s = np.arange(len(c)) * DS
        heading = np.unwrap(np.arctan2(self.tangent[:, 1], self.tangent[:, 0]))
        dh = np.gradient(heading) / DS
        self.curvature = ndimage.uniform_filter1d(dh, 9, mode="wrap")
        self._build_grid()
        self.obstacle_s, self.obstacle_lat = self._locate_points(self.obstacles[:, :2])

    @property
    def length(self) -> float:
        """The loop's length in metres."""
        return len(self.centerline) * DS

    # --- where things are relative to the path -------------------------------------------

    def _build_grid(self) -> None:
        """A raster whose cells hold the index of the nearest centreline sample."""
        lo = self.centerline.min(axis=0) - 30.0
        hi = self.centerline.max(axis=0) + 30.0
        shape = np.ceil((hi - lo) / GRID_RES).astype(int) + 1
        cells = np.floor((self.centerline - lo) / GRID_RES).astype(int)
        label = np.full(shape, -1, dtype=np.int32)
        label[cells[:, 0], cells[:, 1]] = np.arange(len(cells), dtype=np.int32)
        _, (ix, iy) = ndimage.distance_transform_edt(label < 0, return_indices=True)
        self.grid_origin = lo
        self.grid = label[ix, iy]  # (GX, GY) int32
        self._gx0, self._gy0 = float(lo[0]), float(lo[1])
        self._centre = self.centerline.tolist()  # Python floats for the scalar queries
        self._tangent = self.tangent.tolist()

    def nearest_index(self, xy: np.ndarray) -> np.ndarray:
        """Index of the (approximately) nearest centreline sample for points (..., 2)."""
        cell = ((xy - self.grid_origin) * (1.0 / GRID_RES)).astype(np.int32)
        gx = np.clip(cell[..., 0], 0, self.grid.shape[0] - 1)
        gy = np.clip(cell[..., 1], 0, self.grid.shape[1] - 1)
        return self.grid[gx, gy]

    def _locate_points(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self.nearest_index(xy)
        rel = xy - self.centerline[k]
        s = (self.s[k] + np.sum(rel * self.tangent[k], axis=-1)) % self.length
        lat = np.sum(rel * self.normal[k], axis=-1)
        return s, lat

    def locate(self, x: float, y: float) -> tuple[float, float, int]:
        """(s along the path, lateral offset to the left of the centre, nearest sample index).

        Plain Python arithmetic: called several times a frame for one point, where numpy's
        per-call overhead would cost more than the work.
        """
        x, y = float(x), float(y)
        gx = min(max(int((x - self._gx0) * (1.0 / GRID_RES)), 0), self.grid.shape[0] - 1)
        gy = min(max(int((y - self._gy0) * (1.0 / GRID_RES)), 0), self.grid.shape[1] - 1)
        k = int(self.grid[gx, gy])
        cx, cy = self._centre[k]
        tx, ty = self._tangent[k]
        rx, ry = x - cx, y - cy
        s = (k * DS + rx * tx + ry * ty) % self.length
        return s, ry * tx - rx * ty, k

    def index_at(self, s: float | np.ndarray) -> np.ndarray:
        return (np.round(np.asarray(s) / DS).astype(int)) % len(self.centerline)

    def point_at(self, s: float, lat: float = 0.0) -> np.ndarray:
        """The world point at arc length s and lateral offset lat (left positive), (2,)."""
        m = len(self._centre)
        f = (s % self.length) / DS
        i0 = int(f) % m
        i1 = (i0 + 1) % m
        w = f - int(f)
        (ax, ay), (bx, by) = self._centre[i0], self._centre[i1]
        tx, ty = self._tangent[i0]
        return np.array([ax + (bx - ax) * w - lat * ty, ay + (by - ay) * w + lat * tx])

    def heading_at(self, s: float) -> float:
        tx, ty = self._tangent[int(round(s / DS)) % len(self._centre)]
        return math.atan2(ty, tx)

    def half_width_at(self, s: float) -> float:
        return float(self.half_width[int(round(s / DS)) % len(self._centre)])

    def max_curvature(self, s: float, ahead: float) -> float:
        """The largest |curvature| between s and s + ahead, 1/metres."""
        idx = self.index_at(s + np.arange(0.0, ahead + DS, DS))
        return float(np.abs(self.curvature[idx]).max())

    def obstacles_between(self, s0: float, s1: float) -> np.ndarray:
        """Indices of obstacles whose arc length lies in [s0, s1) (wrapping around the loop)."""
        ds = (self.obstacle_s - s0) % self.length
        return np.flatnonzero(ds < (s1 - s0))

    def to_datasets(self) -> dict[str, np.ndarray]:
        """The geometry a run stores, so a 3D view can draw the world later (docs/SIMULATOR.md)."""
        return {
            "world/centerline": self.centerline.astype(np.float32),
            "world/half_width": self.half_width.astype(np.float32),
            "world/shrubs": self.shrubs.astype(np.float32),
            "world/shrub_height": self.shrub_height.astype(np.float32),
            "world/obstacles": self.obstacles.astype(np.float32),
        }

    @staticmethod
    def generate(seed: int, condition: str | Condition = "day") -> World:
        """A new world from a seed; the same seed gives the same geometry under any condition."""
        cond = condition if isinstance(condition, Condition) else Condition.parse(condition)
        rng = np.random.default_rng([int(seed), 0x5EED])
        centre = _make_loop(rng)
        m = len(centre)
        half_width = _smooth_noise(rng, m, 400, 0.75, 1.5)
        surface: Surface = "sidewalk" if rng.random() < 0.5 else "trail"
        world = World(
            seed,
            cond,
            surface,
            centre,
            half_width,
            np.zeros((0, 3)),
            np.zeros(0),
            np.zeros((0, 4)),
            np.full((m, 2), np.nan),
        )
        shrubs, heights, edge = _line_with_shrubs(rng, world)
        decor, decor_h = _scatter_decor(rng, world)
        obstacles = _place_obstacles(rng, world)
        return World(
            seed,
            cond,
            surface,
            centre,
            half_width,
            np.concatenate([shrubs, decor]),
            np.concatenate([heights, decor_h]),
            obstacles,
            edge,
        )


def _smooth_noise(
    rng: np.random.Generator, m: int, period: int, lo: float, hi: float
) -> np.ndarray:
    """Periodic smooth noise over m samples, correlated over about `period` samples, in [lo, hi]."""
    n = max(2, m // period)
    knots = rng.uniform(lo, hi, n)
    x = np.arange(m) / m * n
    i0 = np.floor(x).astype(int) % n
    w = x - np.floor(x)
    w = w * w * (3 - 2 * w)  # smoothstep between knots
    return knots[i0] * (1 - w) + knots[(i0 + 1) % n] * w


def _make_loop(rng: np.random.Generator) -> np.ndarray:
    """A closed, star-shaped curve resampled every DS metres, with bends of varied radius.

    Harmonics 2..11 of random amplitude bend a circle of radius 25-40 m; amplitudes shrink until
    the tightest bend has a radius of at least 4 m (a model car turns in 0.7 m, a sidewalk
    does not bend that hard). About half the path bends tighter than 20 m and a fifth tighter
    than 10 m, so the steer a bend asks for (0.03-0.09 from straight) stands well above the
    experts' noise: the camera sees what the driver will do next.
    """
    r0 = rng.uniform(25.0, 40.0)
    ks = np.arange(2, 12)
    amp = rng.uniform(0.3, 1.0, ks.size) * 0.6 / ks**1.1
    phase = rng.uniform(0, 2 * np.pi, ks.size)
    theta = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    for _ in range(30):
        r = r0 * (1 + (amp[:, None] * np.cos(ks[:, None] * theta + phase[:, None])).sum(0))
        pts = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
        seg = np.linalg.norm(np.diff(pts, axis=0, append=pts[:1]), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        length = s[-1]
        sq = np.arange(0.0, length - DS / 2, DS)
        closed = np.concatenate([pts, pts[:1]])
        out = np.stack([np.interp(sq, s, closed[:, 0]), np.interp(sq, s, closed[:, 1])], axis=1)
        if r.min() > 0.3 * r0 and _min_radius(out) >= 4.0:
            return out
        amp *= 0.9
    return out


def _min_radius(c: np.ndarray) -> float:
    d = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    k = ndimage.uniform_filter1d(np.gradient(h) / DS, 9, mode="wrap")
    return float(1.0 / max(np.abs(k).max(), 1e-9))


def _line_with_shrubs(
    rng: np.random.Generator, world: World
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Alternate shrub-lined and open stretches; return shrubs, heights and the boundary."""
    m = len(world.centerline)
    edge = np.full((m, 2), np.nan)
    shrubs, heights = [], []
    s = 0.0
    while s < world.length - 5.0:
        length = rng.uniform(12.0, 35.0)
        kind = rng.choice(["left", "right", "both", "open", "open"])
        s_end = min(s + length, world.length - 2.0)
        sides = {"left": [1], "right": [-1], "both": [1, -1], "open": []}[str(kind)]
        for side in sides:
            gap = rng.uniform(0.1, 0.35)  # path edge to shrub edge
            pos = s + rng.uniform(0, 0.5)
            while pos < s_end:
                radius = rng.uniform(0.25, 0.5)
                i = int(world.index_at(pos))
                hw = world.half_width[i]
                lat = side * (hw + gap + radius + rng.uniform(0, 0.06))
                shrubs.append([*world.point_at(pos, lat), radius])
                heights.append(rng.uniform(0.3, 0.75))
                pos += radius * rng.uniform(1.1, 1.6)
            idx = world.index_at(np.arange(s, s_end, DS))
            col = 0 if side > 0 else 1
            edge[idx, col] = side * (world.half_width[idx] + gap)
        s = s_end + rng.uniform(0.0, 3.0)
    return np.array(shrubs).reshape(-1, 3), np.array(heights), edge


def _scatter_decor(rng: np.random.Generator, world: World) -> tuple[np.ndarray, np.ndarray]:
    """Bushes and small trees away from the path, so open ground is not empty to the horizon."""
    n = int(world.length / 6)
    s = rng.uniform(0, world.length, n)
    lat = rng.choice([-1, 1], n) * rng.uniform(4.0, 18.0, n)
    pts = np.array([world.point_at(a, b) for a, b in zip(s, lat, strict=True)]).reshape(-1, 2)
    radius = rng.uniform(0.4, 1.2, n)
    # keep them off the loop's other parts: every decor point must be far from all of the path
    k = world.nearest_index(pts)
    far = np.linalg.norm(pts - world.centerline[k], axis=1) > world.half_width[k] + radius + 2.5
    return np.concatenate([pts, radius[:, None]], axis=1)[far], rng.uniform(0.8, 2.5, n)[far]


def _place_obstacles(rng: np.random.Generator, world: World) -> np.ndarray:
    """Cones and boxes on the path every 25-55 m, off centre, leaving room to drive around."""
    out = []
    s = 20.0 + rng.uniform(0, 15)
    while s < world.length - 15:
        kind = CONE if rng.random() < 0.6 else BOX
        size = rng.uniform(0.22, 0.3) if kind == CONE else rng.uniform(0.25, 0.4)
        hw = world.half_width_at(s)
        lat = rng.choice([-1, 1]) * rng.uniform(0.0, 0.45) * hw
        out.append([*world.point_at(s, lat), size, kind])
        s += rng.uniform(25.0, 55.0)
    return np.array(out).reshape(-1, 4)


__all__ = ["BOX", "CONE", "Condition", "GROUNDS", "LIGHTINGS", "World", "WorldError"]
