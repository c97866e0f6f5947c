"""The stereo camera's view of the world, rendered in numpy alone, ~1,800 pairs a second on 2 cores.

How it is fast: the camera is fixed to the car and the ground is flat, so every pixel's ground
point in the car frame is computed once; a frame moves those points into the world and turns
where they are relative to the path into small integers (`render_ground.GroundPass`). Upright
things (shrubs, cones, boxes, the lead car) are vertical cylinders, intersected once per image
column (the camera has no roll) and drawn with a per-kind atlas (`render_objects.ObjectPass`).
All of it lands in one index image for both cameras, stacked; the final RGB is one gather from
`palette.build_table`. The passes keep the first renderer's float arithmetic step by step, so a
pose gives the same bytes as it always did (sample_data/runs stays reproducible).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from multinet.sim import palette as pal
from multinet.sim.render_ground import GroundPass
from multinet.sim.render_objects import ATLAS, BOX_KIND, CAR_KIND, CONE_KIND, SHRUB_KIND, ObjectPass
from multinet.sim.world import World
from multinet.trajectory import CameraParams, pixel_rays


def _periodic_noise(rng: np.random.Generator, n: int, power: float) -> np.ndarray:
    """Tileable n x n noise in [-1, 1] with a 1/f^power spectrum (FFT of white noise)."""
    f = np.fft.fftfreq(n)
    k = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    k[0, 0] = 1.0
    spec = np.fft.fft2(rng.standard_normal((n, n))) / k**power
    spec[0, 0] = 0
    out = np.real(np.fft.ifft2(spec))
    return np.clip(out / (2.5 * out.std()), -1, 1)


def _atlas(rng: np.random.Generator) -> np.ndarray:
    """(4, ATLAS, ATLAS) int16 materials by (kind, height level, across level); -1 transparent."""
    z = (np.arange(ATLAS)[:, None] + 0.5) / ATLAS  # 0 ground .. 1 top
    a = (np.arange(ATLAS)[None, :] + 0.5) / ATLAS * 2 - 1  # -1 left edge .. 1 right edge
    out = np.full((4, ATLAS, ATLAS), -1, dtype=np.int16)
    leaves = rng.choice(
        [pal.LEAF_DARK, pal.LEAF, pal.LEAF_LIGHT], (ATLAS, ATLAS), p=[0.3, 0.45, 0.25]
    )
    leaves = np.where(z < 0.25, np.minimum(leaves, pal.LEAF), leaves)
    dome = z < 0.2 + 0.8 * np.sqrt(np.clip(1 - a**2, 0, 1))
    out[SHRUB_KIND] = np.where(dome, leaves, -1)
    cone = np.abs(a) < 0.12 + 0.88 * (1 - z)
    stripe = (z > 0.42) & (z < 0.62)
    out[CONE_KIND] = np.where(cone, np.where(stripe, pal.CONE_WHITE, pal.CONE_ORANGE), -1)
    out[CONE_KIND][z[:, 0] < 0.07] = pal.TYRE  # the cone's black base
    box = np.where(np.abs(a) < 0.14, pal.TAPE, pal.CARDBOARD)
    out[BOX_KIND] = np.where(z > 0.93, pal.TAPE, box)
    car = np.full((ATLAS, ATLAS), pal.CAR_BODY)
    car = np.where((z < 0.38) & (np.abs(a) > 0.58), pal.TYRE, car)
    car = np.where(
        (z > 0.45) & (z < 0.6) & (np.abs(a) > 0.5) & (np.abs(a) < 0.85), pal.CAR_LIGHT, car
    )
    car = np.where((z > 0.7) & (np.abs(a) < 0.7), pal.CAR_WINDOW, car)
    car = np.where((z > 0.7) & (np.abs(a) >= 0.7), -1, car)
    out[CAR_KIND] = car
    return out


class Renderer:
    """Renders a world's stereo pair for a car pose. Build once per world and camera; reuse.

    `render(pose, lead)` takes the car's (x, y, yaw) in the world and, optionally, the lead car's
    (x, y, yaw), and returns the left and right images, each (height, width, 3) uint8.
    """

    def __init__(
        self, world: World, camera: CameraParams | None = None, *, max_distance: float = 60.0
    ) -> None:
        self.world = world
        self.camera = camera = camera or CameraParams()
        self.max_distance = max_distance
        rng = np.random.default_rng([world.seed, 0xC0102])
        self.look = pal.look_for(world.condition, world.surface)
        self.table = pal.build_table(self.look)  # (N_TABLE, 3) uint8
        self.table32 = pal.packed_table(self.table)  # (N_TABLE,) uint32: r, g, b, 0 bytes
        detail, patch = self._textures(rng)
        self._camera_geometry(detail, patch)
        atlas = _atlas(rng)
        sun = rng.uniform(0, 2 * np.pi)
        self.objects = ObjectPass(
            world,
            self.look.night,
            atlas,
            np.array([math.cos(sun), math.sin(sun)]),
            (self.col_dx, self.col_dy),
            self.slope,
            self.origin,
            camera.hfov_deg,
        )
        self._strided_rgb = self._check_strided_rgb()

    # --- what is computed once ---------------------------------------------------------

    def _textures(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The fine ground texture and the patch levels (flat float32), and the treeline."""
        detail = _periodic_noise(rng, 512, 0.8).astype(np.float32).reshape(-1)
        # patch levels as floats; a frame adds fine detail before quantising, so puddle and mud
        # edges are ragged instead of following the coarse texels
        patch = np.clip(
            (_periodic_noise(rng, 256, 1.8) * 0.6 + 0.5) * pal.N_PATCH, 0, pal.N_PATCH - 0.6
        )
        line = _periodic_noise(rng, 1024, 1.2)[0] + 0.5 * _periodic_noise(rng, 1024, 2.0)[0]
        self.treeline = np.clip(0.03 + 0.05 * line, 0.0, 0.14)  # tan of its elevation per azimuth
        return detail, patch.astype(np.float32).reshape(-1)

    def _camera_geometry(self, detail: np.ndarray, patch: np.ndarray) -> None:
        cam = self.camera
        h, wd = cam.height, cam.width
        rays = np.stack([pixel_rays(cam, "left"), pixel_rays(cam, "right")])  # (2, H, W, 3)
        origin = np.stack([cam.position("left"), cam.position("right")])  # (2, 3)
        horiz = np.linalg.norm(rays[..., :2], axis=-1)  # (2, H, W)
        self.slope = (rays[..., 2] / horiz).astype(np.float32)  # dz per metre of horizontal travel
        mid = rays[:, h // 2]  # (2, W, 3): each column's horizontal direction
        col_dir = mid[..., :2] / np.linalg.norm(mid[..., :2], axis=-1, keepdims=True)
        self.col_dx, self.col_dy = (col_dir[..., i].astype(np.float32) for i in (0, 1))  # (2, W)
        self.col_az = np.arctan2(self.col_dy, self.col_dx)  # (2, W)
        self.origin = origin.astype(np.float32)
        # ground points of the pixels that see the ground within max_distance
        down = rays[..., 2] < -1e-6
        t = np.where(down, origin[:, None, None, 2] / np.maximum(-rays[..., 2], 1e-9), np.inf)
        dist = t * horiz
        ground = down & (dist < self.max_distance)
        gx = origin[:, None, None, 0] + t * rays[..., 0]
        gy = origin[:, None, None, 1] + t * rays[..., 1]
        d = dist[ground]
        footprint = d * d / (cam.focal_px * origin[0, 2])  # metres per pixel along the view
        inv_soft = (1.0 / np.maximum(0.02, 0.7 * footprint)).astype(np.float32)
        fade = (5.0 * np.clip(1.5 / (1 + d / 4.0) - 0.1, 0, 1)).astype(np.float32)
        az = np.arctan2(gy[ground], gx[ground])
        points = (gx[ground].astype(np.float32), gy[ground].astype(np.float32))
        light = self._light_level(d, az)
        self.ground = GroundPass(self.world, detail, patch, ground, points, inv_soft, fade, light)
        # background: the sky gradient above the horizon, haze below it beyond max_distance
        el = np.arctan(self.slope)
        sky = np.clip(el / 0.7 * (pal.N_SKY - 1), 0, pal.N_SKY - 1).astype(np.int32)
        self.background = (pal.SKY_BASE + sky).astype(np.int32)  # (2, H, W)
        rows = np.flatnonzero((self.slope > 0).any(axis=(0, 2)))
        self.sky_rows = slice(0, int(rows.max()) + 1 if rows.size else 0)
        # the slope of the sky rows' pixels, +inf where they look down: the treeline needs
        # 0 <= slope < its height, and inf is never below it
        sky_slope = self.slope[:, self.sky_rows]
        self.sky_slope = np.where(sky_slope >= 0, sky_slope, np.float32(np.inf))
        self._frame = np.empty((2, h, wd), dtype=np.int32)
        self.n_pixels = 2 * h * wd
        g = self.ground.rows
        self.other_rows = [r for r in (slice(0, g.start), slice(g.stop, h)) if r.start < r.stop]
        self.off_ground_bg = self.background.reshape(-1)[self.ground.off_ground]

    def _light_level(self, d: np.ndarray, az: np.ndarray) -> np.ndarray:
        """Static light level per ground point: haze by day, headlight at night."""
        if self.look.night:
            beam = np.exp(-((az / 0.6) ** 2)) / (1 + (d / 4.0) ** 2)
            f = np.clip(0.02 + 1.1 * beam, 0, 1)
        else:
            f = 1 - np.exp(-d / 55.0)
        return np.clip(np.round(f * (pal.N_LIGHT - 1)), 0, pal.N_LIGHT - 1).astype(np.int32)

    def _check_strided_rgb(self) -> bool:
        """Whether numpy writes 4-byte pixels 3 bytes apart in order (see `_rgb`); else plain."""
        idx = np.arange(self.n_pixels, dtype=np.int32).reshape(self._frame.shape)
        idx %= len(self.table)
        return bool(np.array_equal(self._rgb(idx, True), np.take(self.table, idx, axis=0)))

    # --- what is done per frame --------------------------------------------------------

    def render(
        self, pose: Sequence[float], lead: Sequence[float] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair seen from pose (x, y, yaw): left and right, each (H, W, 3) uint8."""
        rgb = self._rgb(self.index_image(pose, lead), self._strided_rgb)  # (2, H, W, 3) uint8
        return rgb[0], rgb[1]

    def _rgb(self, idx: np.ndarray, strided: bool) -> np.ndarray:
        """Colours of table indices (2, H, W) -> a new (2, H, W, 3) uint8 array.

        Strided: gather 4-byte (r, g, b, 0) pixels, then store them 3 bytes apart, in order, so
        each pixel's 0 byte is overwritten by the next pixel's red: half the time of gathering
        3-byte rows.
        """
        if not strided:
            return self.table.take(idx, axis=0)
        n = idx.size
        out = np.empty(3 * n + 1, dtype=np.uint8)
        packed = np.ndarray((n,), dtype=np.uint32, buffer=out, strides=(3,))
        packed[...] = self.table32.take(idx.reshape(-1), mode="wrap")
        return out[: 3 * n].reshape(*idx.shape, 3)

    def index_image(self, pose: Sequence[float], lead: Sequence[float] | None = None) -> np.ndarray:
        """The (2, H, W) table indices of both cameras' pixels; `render` gathers their colours.

        The array is the renderer's own, overwritten by the next call.
        """
        x, y, yaw = (float(p) for p in pose[:3])
        idx = self._frame
        for rows in self.other_rows:
            np.copyto(idx[:, rows], self.background[:, rows])
        self._treeline(idx, yaw)
        self.ground(x, y, yaw, idx[:, self.ground.rows])
        idx.reshape(-1)[self.ground.off_ground] = self.off_ground_bg
        self.objects(idx, x, y, yaw, lead)
        return idx

    def _treeline(self, idx: np.ndarray, yaw: float) -> None:
        rows = self.sky_rows
        n = self.treeline.size
        col = ((yaw + self.col_az) * (n / (2 * np.pi))).astype(np.int64) % n  # (2, W)
        height = self.treeline[col][:, None, :]  # (2, 1, W) tan of the treeline's elevation
        np.copyto(idx[:, rows], pal.TREELINE, where=self.sky_slope < height)


__all__ = ["Renderer"]
