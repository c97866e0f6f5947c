"""The stereo camera's view of the world, rendered in numpy alone, well over 1,000 pairs a second.

How it is fast: the camera is fixed to the car and the ground is flat, so every pixel's ground
point in the car frame is computed once. A frame then only moves those points into the world,
asks the world's nearest-sample grid where they are relative to the path, and turns that into
small integers (path blend, texture, patch, light). Upright things (shrubs, cones, boxes, the
lead car) are vertical cylinders, intersected once per image column (the camera has no roll),
and drawn with a per-kind atlas giving their silhouette (domes, cones) and material. All of it
lands in one index image per camera; the final RGB is one gather from `palette.build_table`.
Both cameras are done together, stacked, to halve numpy's per-call overhead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from multinet.sim import palette as pal
from multinet.sim.world import CONE, World
from multinet.trajectory import CameraParams, pixel_rays

SHRUB_KIND, CONE_KIND, BOX_KIND, CAR_KIND = range(4)  # rows of the atlas
ATLAS = 32  # atlas resolution in height and across
DETAIL_PER_M = 66.6  # texels per metre of the fine ground texture (1.5 cm texels)
PATCH_PER_M = 5.0  # texels per metre of the coarse patch texture (grass vs dirt, puddles)
LEAD_RADIUS, LEAD_HEIGHT = 0.14, 0.22  # the lead car seen as an upright cylinder, metres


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
        self._textures(rng)
        self._camera_geometry()
        self._static_objects()
        atlas = _atlas(rng).reshape(-1).astype(np.int32)
        self.atlas_index = np.where(
            atlas >= 0, pal.OBJECT_BASE + atlas * (pal.N_SHADE * pal.N_LIGHT), -1
        ).astype(np.int32)
        sun = rng.uniform(0, 2 * np.pi)
        self.sun = np.array([math.cos(sun), math.sin(sun)])

    # --- what is computed once ---------------------------------------------------------

    def _textures(self, rng: np.random.Generator) -> None:
        self.detail = _periodic_noise(rng, 512, 0.8).astype(np.float32).reshape(-1)
        # patch levels as floats; a frame adds fine detail before quantising, so puddle and mud
        # edges are ragged instead of following the coarse texels
        patch = np.clip(
            (_periodic_noise(rng, 256, 1.8) * 0.6 + 0.5) * pal.N_PATCH, 0, pal.N_PATCH - 0.6
        )
        self.patch = patch.astype(np.float32).reshape(-1)
        line = _periodic_noise(rng, 1024, 1.2)[0] + 0.5 * _periodic_noise(rng, 1024, 2.0)[0]
        self.treeline = np.clip(0.03 + 0.05 * line, 0.0, 0.14)  # tan of its elevation per azimuth
        w = self.world
        self.cx, self.cy = (
            np.ascontiguousarray(w.centerline[:, i], dtype=np.float32) for i in (0, 1)
        )
        self.tx, self.ty = (np.ascontiguousarray(w.tangent[:, i], dtype=np.float32) for i in (0, 1))
        self.half_width = w.half_width.astype(np.float32)
        self.s_plus = (w.s + 1200.0).astype(np.float32)  # positive, a multiple of the slab length
        self.grid = w.grid.reshape(-1).astype(np.int16 if len(w.s) < 32000 else np.int32)
        self.grid_ny = w.grid.shape[1]
        self.grid_max = np.array(w.grid.shape) - 1

    def _camera_geometry(self) -> None:
        cam, w = self.camera, self.world
        h, wd = cam.height, cam.width
        rays = np.stack([pixel_rays(cam, "left"), pixel_rays(cam, "right")])  # (2, H, W, 3)
        origin = np.stack([cam.position("left"), cam.position("right")])  # (2, 3)
        horiz = np.linalg.norm(rays[..., :2], axis=-1)  # (2, H, W)
        self.slope = (rays[..., 2] / horiz).astype(np.float32)  # dz per metre of horizontal travel
        mid = rays[:, h // 2]  # (2, W, 3): each column's horizontal direction
        col_dir = mid[..., :2] / np.linalg.norm(mid[..., :2], axis=-1, keepdims=True)
        self.col_dx, self.col_dy = (col_dir[..., i].astype(np.float32) for i in (0, 1))  # (2, W)
        self.col_az = np.arctan2(self.col_dy, self.col_dx)  # (2, W)
        self.row_slope_min = self.slope.min(axis=(0, 2))  # (H,) for the rows objects can reach
        self.row_slope_max = self.slope.max(axis=(0, 2))
        self.fov_tan = np.float32(math.tan(math.radians(min(cam.hfov_deg / 2 + 4, 80))))
        self.obj_range = np.float32(30.0)
        self.origin = origin.astype(np.float32)
        # ground points of the pixels that see the ground within max_distance
        down = rays[..., 2] < -1e-6
        t = np.where(down, origin[:, None, None, 2] / np.maximum(-rays[..., 2], 1e-9), np.inf)
        dist = t * horiz
        ground = down & (dist < self.max_distance)
        self.ground_pos = np.flatnonzero(ground)
        gx = origin[:, None, None, 0] + t * rays[..., 0]
        gy = origin[:, None, None, 1] + t * rays[..., 1]
        self.gx, self.gy = gx[ground].astype(np.float32), gy[ground].astype(np.float32)
        d = dist[ground]
        footprint = d * d / (cam.focal_px * origin[0, 2])  # metres per pixel along the view
        self.inv_soft = (1.0 / np.maximum(0.02, 0.7 * footprint)).astype(np.float32)
        self.fade = (5.0 * np.clip(1.5 / (1 + d / 4.0) - 0.1, 0, 1)).astype(np.float32)
        az = np.arctan2(gy[ground], gx[ground])
        self.ground_light = (pal.N_GROUND * 0 + self._light_level(d, az)).astype(np.int32)
        # background: the sky gradient above the horizon, haze below it beyond max_distance
        el = np.arctan(self.slope)
        sky = np.clip(el / 0.7 * (pal.N_SKY - 1), 0, pal.N_SKY - 1).astype(np.int32)
        self.background = (pal.SKY_BASE + sky).astype(np.int32)  # (2, H, W)
        rows = np.flatnonzero((self.slope > 0).any(axis=(0, 2)))
        self.sky_rows = slice(0, int(rows.max()) + 1 if rows.size else 0)
        self._frame = np.empty((2, h, wd), dtype=np.int32)
        self.n_pixels = 2 * h * wd
        del w

    def _light_level(self, d: np.ndarray, az: np.ndarray) -> np.ndarray:
        """Static light level per ground point or object: haze by day, headlight at night."""
        if self.look.night:
            beam = np.exp(-((az / 0.6) ** 2)) / (1 + (d / 4.0) ** 2)
            f = np.clip(0.02 + 1.1 * beam, 0, 1)
        else:
            f = 1 - np.exp(-d / 55.0)
        return np.clip(np.round(f * (pal.N_LIGHT - 1)), 0, pal.N_LIGHT - 1).astype(np.int32)

    def _static_objects(self) -> None:
        w = self.world
        kind = np.where(w.obstacles[:, 3] == CONE, CONE_KIND, BOX_KIND)
        size = w.obstacles[:, 2]
        radius = np.where(kind == CONE_KIND, 0.42 * size, 0.5 * size)
        height = np.where(kind == CONE_KIND, size, 0.8 * size)
        self.obj_xy = np.concatenate([w.shrubs[:, :2], w.obstacles[:, :2]]).astype(np.float32)
        self.obj_r = np.concatenate([w.shrubs[:, 2], radius]).astype(np.float32)
        self.obj_h = np.concatenate([w.shrub_height, height]).astype(np.float32)
        self.obj_kind = np.concatenate([np.full(len(w.shrubs), SHRUB_KIND), kind]).astype(np.int32)

    # --- what is done per frame --------------------------------------------------------

    def render(
        self, pose: Sequence[float], lead: Sequence[float] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair seen from pose (x, y, yaw): left and right, each (H, W, 3) uint8."""
        idx = self.index_image(pose, lead)
        rgb = np.take(self.table, idx, axis=0)  # (2, H, W, 3) uint8
        return rgb[0], rgb[1]

    def index_image(self, pose: Sequence[float], lead: Sequence[float] | None = None) -> np.ndarray:
        """The (2, H, W) table indices of both cameras' pixels; `render` gathers their colours."""
        x, y, yaw = (float(p) for p in pose[:3])
        idx = self._frame
        np.copyto(idx, self.background)
        self._treeline(idx, yaw)
        idx.reshape(-1)[self.ground_pos] = self._ground(x, y, yaw)
        self._objects(idx, x, y, yaw, lead)
        return idx

    def _treeline(self, idx: np.ndarray, yaw: float) -> None:
        rows = self.sky_rows
        n = self.treeline.size
        col = ((yaw + self.col_az) * (n / (2 * np.pi))).astype(np.int64) % n  # (2, W)
        height = self.treeline[col][:, None, :]  # (2, 1, W) tan of the treeline's elevation
        top = self.slope[:, rows]
        mask = (top >= 0) & (top < height)
        idx[:, rows][mask] = pal.TREELINE

    def _ground(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Table indices of the ground pixels (P,): where each is relative to the path, etc."""
        f32 = np.float32
        c, s = f32(math.cos(yaw)), f32(math.sin(yaw))
        wx = self.gx * c - self.gy * s + f32(x)  # (P,) world metres
        wy = self.gx * s + self.gy * c + f32(y)
        ox, oy = self.world.grid_origin
        cx = np.clip(((wx - f32(ox)) * f32(4.0)).astype(np.int32), 0, self.grid_max[0])
        cy = np.clip(((wy - f32(oy)) * f32(4.0)).astype(np.int32), 0, self.grid_max[1])
        k = np.take(self.grid, cx * self.grid_ny + cy)  # nearest centreline sample (GRID_RES 0.25)
        rx, ry = wx - np.take(self.cx, k), wy - np.take(self.cy, k)
        tx, ty = np.take(self.tx, k), np.take(self.ty, k)
        lat = ry * tx - rx * ty  # metres left of the centre
        edge = np.abs(lat) - np.take(self.half_width, k)  # > 0 outside the path, metres
        blend = np.clip(f32(0.5) - edge * self.inv_soft, 0.0, 1.0)
        bq = (blend * f32(pal.N_BLEND - 1) + f32(0.5)).astype(np.int32)
        ux = (wx * f32(DETAIL_PER_M) + f32(65536.0)).astype(np.int32) & 511
        uy = (wy * f32(DETAIL_PER_M) + f32(65536.0)).astype(np.int32) & 511
        detail = np.take(self.detail, (uy << 9) | ux)  # (P,) in [-1, 1]
        dq = (detail * self.fade + f32(6.5)).astype(np.int32)  # 1..11; 0 is kept for joints
        if self.world.surface == "sidewalk":
            along = np.take(self.s_plus, k) + rx * tx + ry * ty
            slab = (along * f32(64 / 1.2)).astype(np.int32) & 63
            dq *= slab >= 2  # joints between 1.2 m slabs: detail level 0
        else:
            rut = np.abs(np.abs(lat) - f32(0.3)) < f32(0.06)
            dq -= rut * (dq >> 1)  # two worn tracks, darker
        px = (wx * f32(PATCH_PER_M) + f32(65536.0)).astype(np.int32) & 255
        py = (wy * f32(PATCH_PER_M) + f32(65536.0)).astype(np.int32) & 255
        pq = (np.take(self.patch, (py << 8) | px) + detail * f32(0.6)).astype(np.int32)
        np.clip(pq, 0, pal.N_PATCH - 1, out=pq)
        return ((bq * pal.N_DETAIL + dq) * pal.N_PATCH + pq) * pal.N_LIGHT + self.ground_light

    def _objects(
        self, idx: np.ndarray, x: float, y: float, yaw: float, lead: Sequence[float] | None
    ) -> None:
        """Intersect every image column with the upright objects in view; draw the nearest."""
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = self.obj_xy[:, 0] - np.float32(x), self.obj_xy[:, 1] - np.float32(y)
        fx, fy = np.float32(c) * dx + np.float32(s) * dy, np.float32(c) * dy - np.float32(s) * dx
        r, h, kind = self.obj_r, self.obj_h, self.obj_kind
        keep = (fx > -r) & (fx < self.obj_range) & (np.abs(fy) < fx * self.fov_tan + r + 0.2)
        fx, fy, r, h, kind = fx[keep], fy[keep], r[keep], h[keep], kind[keep]
        if lead is not None and np.isfinite(lead[0]):
            ldx, ldy = lead[0] - x, lead[1] - y
            fx = np.append(fx, np.float32(c * ldx + s * ldy))
            fy = np.append(fy, np.float32(c * ldy - s * ldx))
            r, h = np.append(r, np.float32(LEAD_RADIUS)), np.append(h, np.float32(LEAD_HEIGHT))
            kind = np.append(kind, CAR_KIND)
        if fx.size == 0:
            return
        ox = fx[None, :] - self.origin[:, 0, None]  # (2, K) relative to each camera
        oy = fy[None, :] - self.origin[:, 1, None]
        b = self.col_dx[..., None] * ox[:, None, :]  # (2, W, K): distance to closest approach
        b += self.col_dy[..., None] * oy[:, None, :]
        disc = b * b
        disc -= (ox * ox + oy * oy - r * r)[:, None, :]
        miss = disc <= 0
        np.sqrt(np.abs(disc), out=disc)
        t = np.subtract(b, disc, out=b)  # (2, W, K) distance to the surface along the column
        miss |= t < 0.05
        t[miss] = 1e4
        j = np.argmin(t, axis=2)  # (2, W) nearest object per column
        tcol = np.take_along_axis(t, j[..., None], axis=2)[..., 0]  # (2, W)
        self._draw_columns(idx, j, tcol, ox, oy, r, h, kind, yaw)

    def _draw_columns(
        self,
        idx: np.ndarray,
        j: np.ndarray,
        tcol: np.ndarray,
        ox: np.ndarray,
        oy: np.ndarray,
        r: np.ndarray,
        h: np.ndarray,
        kind: np.ndarray,
        yaw: float,
    ) -> None:
        """Per column: shade, light, atlas column; per pixel: height on the object -> material."""
        hit = tcol < 1e4
        cox = np.take_along_axis(ox, j, axis=1)  # (2, W) object centre relative to the camera
        coy = np.take_along_axis(oy, j, axis=1)
        rj, hj = r[j], h[j]
        dxc, dyc = self.col_dx, self.col_dy
        across = np.clip((dxc * coy - dyc * cox) / rj, -0.999, 0.999)  # -1 left .. 1 right
        nx, ny = (tcol * dxc - cox) / rj, (tcol * dyc - coy) / rj  # surface normal, car frame
        if self.look.night:
            lit = -(nx * dxc + ny * dyc)
        else:
            c, s = math.cos(yaw), math.sin(yaw)
            lit = nx * (c * self.sun[0] + s * self.sun[1]) + ny * (
                c * self.sun[1] - s * self.sun[0]
            )
        shade = np.clip((lit * 0.5 + 0.5) * pal.N_SHADE, 0, pal.N_SHADE - 1).astype(np.int32)
        col_add = shade * pal.N_LIGHT + self._light_level(tcol, self.col_az)  # (2, W)
        col_atlas = kind[j] * (ATLAS * ATLAS) + ((across + 1) * (ATLAS / 2)).astype(np.int32)
        # atlas row as a linear function of the pixel's slope: z = cam height + t * slope
        scale = np.where(hit, ATLAS / hj, 0.0)  # (2, W) atlas rows per metre
        a0 = np.where(hit, self.origin[:, 2, None] * scale, -1e3).astype(np.float32)
        a1 = (tcol * scale).astype(np.float32)
        lo = float(np.min(np.where(hit, -self.origin[:, 2, None] / tcol, 1.0)))
        hi = float(np.max(np.where(hit, (hj - self.origin[:, 2, None]) / tcol, -1.0)))
        rows = np.flatnonzero((self.row_slope_max >= lo) & (self.row_slope_min <= hi))
        if rows.size == 0:
            return
        band = slice(int(rows[0]), int(rows[-1]) + 1)
        zq = (a0[:, None, :] + a1[:, None, :] * self.slope[:, band]).astype(np.int32)  # (2, B, W)
        inside = zq.view(np.uint32) < ATLAS
        zq *= ATLAS
        zq += col_atlas[:, None, :]
        mat = np.take(self.atlas_index, zq, mode="clip")  # table offset of the material, -1 clear
        inside &= mat >= 0
        mat += col_add[:, None, :]
        np.copyto(idx[:, band], mat, where=inside)


__all__ = ["Renderer"]
