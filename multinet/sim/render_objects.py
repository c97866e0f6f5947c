"""The upright-object pass of the renderer: shrubs, cones, boxes and the lead car, per frame.

Objects are vertical cylinders and the camera has no roll, so each image column meets an object
along one horizontal ray: every column is intersected with every object in view (one (2, W, K)
pass), the nearest hit per column is shaded once, and the pixels of a band of rows take their
material from a per-kind atlas (silhouettes of domes and cones, stripes, windows).

Why it is written this way: most calls here are on a few hundred numbers, where numpy's ~1-3 us
per call is the cost, so the pass stacks x with y, keeps per-object constants in one table read
with one gather, and selects with arithmetic and `maximum` instead of masks. The float32 (and,
for the sun's shading, float64) arithmetic is the first renderer's, step by step, so its pixels
are the same to the bit.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence

import numpy as np

from multinet.sim import palette as pal
from multinet.sim.world import CONE, World

SHRUB_KIND, CONE_KIND, BOX_KIND, CAR_KIND = range(4)  # rows of the atlas
ATLAS = 32  # atlas resolution in height and across
LEAD_RADIUS, LEAD_HEIGHT = 0.14, 0.22  # the lead car seen as an upright cylinder, metres
OBJECT_RANGE = 30.0  # metres ahead beyond which nothing upright is drawn
TRANSPARENT = -(1 << 24)  # an atlas entry that is not part of the object
NO_HIT = 1e4  # a column's distance when it hits nothing, metres


def _ordered(x: np.ndarray | int, dtype: type) -> np.ndarray:
    """Float <-> integer key mapping that keeps the order (an involution on the bit patterns)."""
    itype = np.int32 if dtype == np.float32 else np.int64
    bits = np.asarray(x).astype(itype)
    return np.where(bits >= 0, bits, np.iinfo(itype).min - bits).astype(itype)


def step_thresholds(
    level_of: Callable[[np.ndarray], np.ndarray], levels: int, lo: float, hi: float, dtype: type
) -> np.ndarray:
    """The least x in [lo, hi] of each level 1 .. levels - 1 of a non-decreasing step function.

    Then `searchsorted(thresholds, x, side="right")` is level_of(x), clipped to the range: one
    call instead of the handful of numpy calls that compute and quantise it. level_of is run on
    arrays of x in `dtype`, the dtype the frame computes in, so the thresholds are the exact
    float where each level starts.
    """
    itype = np.int32 if dtype == np.float32 else np.int64
    key = lambda v: int(_ordered(np.array(v, dtype).view(itype), dtype))  # noqa: E731
    lo_k = [key(lo)] * (levels - 1)
    hi_k = [key(hi)] * (levels - 1)
    want = np.arange(1, levels)
    while any(a < b for a, b in zip(lo_k, hi_k, strict=True)):
        mid = [a + (b - a) // 2 for a, b in zip(lo_k, hi_k, strict=True)]
        x = _ordered(np.array(mid, dtype=np.int64), dtype).view(dtype)
        above = level_of(x) >= want
        lo_k = [a if up else m + 1 for a, m, up in zip(lo_k, mid, above, strict=True)]
        hi_k = [m if up else b for b, m, up in zip(hi_k, mid, above, strict=True)]
    return _ordered(np.array(lo_k, dtype=np.int64), dtype).view(dtype)


class ObjectPass:
    """Draws the nearest upright object of every image column into a frame of table indices."""

    def __init__(
        self,
        world: World,
        night: bool,
        atlas: np.ndarray,
        sun: np.ndarray,
        columns: tuple[np.ndarray, np.ndarray],
        slope: np.ndarray,
        origin: np.ndarray,
        hfov_deg: float,
    ) -> None:
        """atlas (4, ATLAS, ATLAS) materials (-1 clear); sun (2,) its direction, float64.

        columns: each column's horizontal direction x, y in the car frame, (2, W) float32 each;
        slope (2, H, W) float32 dz per metre of each pixel's ray; origin (2, 3) the cameras.
        """
        self.night = night
        self.sun = sun
        self.col_dx, self.col_dy = columns
        self.col_dxy = np.stack(columns)  # (x y, 2, W)
        self.col_dyx = self.col_dxy[::-1].copy()
        self.col_dxy4 = self.col_dxy[..., None]  # (x y, 2, W, 1)
        col_az = np.arctan2(self.col_dy, self.col_dx)  # (2, W) as the first renderer had it
        self.col_beam = np.exp(-((col_az / 0.6) ** 2))  # headlight across the view, at night
        self.slope = slope
        self.origin = origin
        self.origin_xy = np.ascontiguousarray(origin[:, :2].T)[:, :, None]  # (x y, 2, 1)
        self.fov_tan = np.float32(math.tan(math.radians(min(hfov_deg / 2 + 4, 80))))
        self.obj_range = np.float32(OBJECT_RANGE)
        self._rows(slope)
        self._steps()
        self._static_objects(world, float(origin[0, 2]))
        self._atlas_index(atlas)
        width = slope.shape[2]
        self._col_f = np.empty((2, width), dtype=np.float32)
        self._cam = np.zeros((2, 1), dtype=np.intp)  # flat offset of each camera's K objects
        self._pairs = np.empty(0, dtype=np.float32)  # column x object scratch

    def _steps(self) -> None:
        """Where each quantised level starts, for `searchsorted` (see `step_thresholds`).

        across -> atlas column; lit -> shade (float64 by the sun, float32 by the headlight);
        distance -> haze level by day (its exp was checked monotone on all float32 in [0, 1e4]).
        """

        def across(a: np.ndarray) -> np.ndarray:
            return ((np.clip(a, -0.999, 0.999) + 1) * (ATLAS / 2)).astype(np.int32)

        def shade(lit: np.ndarray) -> np.ndarray:
            return np.clip((lit * 0.5 + 0.5) * pal.N_SHADE, 0, pal.N_SHADE - 1).astype(np.int32)

        def haze(d: np.ndarray) -> np.ndarray:
            f = 1 - np.exp(-d / 55.0)
            return np.clip(np.round(f * (pal.N_LIGHT - 1)), 0, pal.N_LIGHT - 1).astype(np.int32)

        self.across_steps = step_thresholds(across, ATLAS, -2.0, 2.0, np.float32)
        self.shade_steps = {
            t: step_thresholds(shade, pal.N_SHADE, -4.0, 4.0, t) for t in (np.float32, np.float64)
        }
        self.haze_steps = step_thresholds(haze, pal.N_LIGHT, 0.0, 2 * NO_HIT, np.float32)

    def _rows(self, slope: np.ndarray) -> None:
        """Per image row the least and greatest slope, to find the rows an object spans."""
        self.row_slope_min = slope.min(axis=(0, 2))  # (H,)
        self.row_slope_max = slope.max(axis=(0, 2))
        self.row_neg_min = (-self.row_slope_min).tolist()  # rising when slopes fall down rows
        self.row_neg_max = (-self.row_slope_max).tolist()
        self.row_slopes_fall = bool(
            np.all(np.diff(self.row_neg_min) >= 0) and np.all(np.diff(self.row_neg_max) >= 0)
        )

    def _static_objects(self, w: World, cam_height: float) -> None:
        """Objects as columns of arrays; slot N, the last, is the lead car when there is one."""
        kind = np.where(w.obstacles[:, 3] == CONE, CONE_KIND, BOX_KIND)
        size = w.obstacles[:, 2]
        radius = np.where(kind == CONE_KIND, 0.42 * size, 0.5 * size)
        height = np.where(kind == CONE_KIND, size, 0.8 * size)
        xy = np.concatenate([w.shrubs[:, :2], w.obstacles[:, :2]]).astype(np.float32)
        self.obj_xy = np.ascontiguousarray(xy.T)  # (2, N) world metres
        self.n_objects = n = xy.shape[0]
        r = np.concatenate([w.shrubs[:, 2], radius, [LEAD_RADIUS]]).astype(np.float32)
        h = np.concatenate([w.shrub_height, height, [LEAD_HEIGHT]]).astype(np.float32)
        kinds = np.concatenate([np.full(len(w.shrubs), SHRUB_KIND), kind, [CAR_KIND]])
        self.obj_r, self.obj_r2 = r, r * r
        self.obj_neg_r = -r[:n]
        # per object (N + 1, 6): radius, height, offset of its kind's atlas block (+1: the clear
        # row below), atlas rows per metre, camera height in atlas rows, height above the camera
        oz = np.float32(cam_height)  # both cameras' (CameraParams.position)
        scale = np.float32(ATLAS) / h
        atlas_base = (kinds * (ATLAS * (ATLAS + 2)) + 1).astype(np.float32)
        self.obj_table = np.stack([r, h, atlas_base, scale, oz * scale, h - oz], axis=1)
        self._of = np.empty((4, 2, n + 1), dtype=np.float32)  # per-frame scratch
        self._ob = np.empty((2, n + 1), dtype=bool)
        self._xy = np.empty((2, 1), dtype=np.float32)

    def _atlas_index(self, atlas: np.ndarray) -> None:
        """Atlas (kind, height, across) as table offsets laid out (kind, across, height + 2).

        Height runs fastest, so a pixel's offset is its column's base plus its atlas row; the two
        extra rows, below and above, are clear and take the rows off the object (clipped to -1
        and ATLAS) with no test. Clear is a large negative number, still negative after the shade
        and light are added.
        """
        base = pal.OBJECT_BASE + atlas.astype(np.int32) * (pal.N_SHADE * pal.N_LIGHT)
        index = np.where(atlas >= 0, base, TRANSPARENT).transpose(0, 2, 1)  # (4, across, z)
        index = np.pad(index, ((0, 0), (0, 0), (1, 1)), constant_values=TRANSPARENT)
        self.atlas_index = np.ascontiguousarray(index, dtype=np.int32).reshape(-1)

    def __call__(
        self, idx: np.ndarray, x: float, y: float, yaw: float, lead: Sequence[float] | None
    ) -> None:
        """Draw into idx (2, H, W) for the car at (x, y, yaw) and the lead car at lead[:2]."""
        c, s = math.cos(yaw), math.sin(yaw)
        n, f32 = self.n_objects, np.float32
        f, keep = self._of[0], self._ob[0]  # (2, N + 1) car frame; (N + 1,) in view
        d, a, b = self._of[1, :, :n], self._of[2, :, :n], self._of[3, :, :n]
        self._xy[0, 0], self._xy[1, 0] = x, y
        np.subtract(self.obj_xy, self._xy, d)
        np.multiply(d, f32(c), a)  # c dx, c dy
        np.multiply(d, f32(s), b)  # s dx, s dy
        fx, fy = f[0, :n], f[1, :n]
        np.add(a[0], b[1], fx)
        np.subtract(a[1], b[0], fy)
        lim = np.multiply(fx, self.fov_tan, a[0])
        lim += self.obj_r[:n]
        lim += 0.2
        kn, more = keep[:n], self._ob[1, :n]
        np.less(np.abs(fy, a[1]), lim, kn)
        kn &= np.greater(fx, self.obj_neg_r, more)
        kn &= np.less(fx, self.obj_range, more)
        keep[n] = lead is not None and math.isfinite(lead[0])
        if keep[n]:
            ldx, ldy = lead[0] - x, lead[1] - y  # type: ignore[index]
            f[0, n] = np.float32(c * ldx + s * ldy)
            f[1, n] = np.float32(c * ldy - s * ldx)
        ids = keep.nonzero()[0]  # (K,) objects in view, the lead car last
        if ids.size == 0:
            return
        o = f.take(ids, axis=1)[:, None, :] - self.origin_xy  # (x y, 2 cameras, K) metres
        j, tcol = self._nearest_hits(o, ids)
        self._draw_columns(idx, j, tcol, o, ids, yaw)

    def _nearest_hits(self, o: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per column (2, W): the nearest object hit (index into ids) and its distance (NO_HIT).

        o (x y, 2, K): the objects' centres relative to each camera.
        """
        k, wd = ids.size, self.col_dx.shape[1]
        m = 2 * wd * k
        if self._pairs.size < 4 * m:
            self._pairs = np.empty(4 * m, dtype=np.float32)
        bb = self._pairs[: 2 * m].reshape(2, 2, wd, k)
        disc, tmp = (self._pairs[i * m : (i + 1) * m].reshape(2, wd, k) for i in (2, 3))
        np.multiply(self.col_dxy4, o[:, :, None, :], bb)  # dx ox, dy oy
        b = np.add(bb[0], bb[1], bb[0])  # (2, W, K) distance to the closest approach
        np.multiply(b, b, disc)
        oo = o * o
        oo[0] += oo[1]
        disc -= (oo[0] - self.obj_r2.take(ids))[:, None, :]
        miss = disc <= 0
        np.sqrt(np.abs(disc, disc), disc)
        t = np.subtract(b, disc, b)  # (2, W, K) distance to the surface along the column
        miss |= t < 0.05
        # a miss becomes NO_HIT: every t is below it and every hit's t above 0 (no mask)
        np.maximum(t, np.multiply(miss, np.float32(NO_HIT), tmp), out=t)
        j = np.argmin(t, axis=2)  # (2, W) nearest object per column
        flat = j + np.arange(0, m, k).reshape(2, wd)
        return j, t.reshape(-1).take(flat)

    def _draw_columns(
        self, idx: np.ndarray, j: np.ndarray, tcol: np.ndarray, o: np.ndarray, ids: np.ndarray,
        yaw: float,
    ) -> None:  # fmt: skip
        """Per column: shade, light, atlas column; per pixel: height on the object -> material."""
        hit = tcol < NO_HIT
        t_min = np.minimum.reduce(tcol, axis=1)  # (2,) nearest hit per camera
        if t_min[0] >= NO_HIT and t_min[1] >= NO_HIT:
            return
        self._cam[1, 0] = ids.size
        centre = o.reshape(2, -1).take(j + self._cam, axis=1)  # (x y, 2, W) its centre
        obj = self.obj_table.take(ids.take(j), axis=0)  # (2, W, 6) see _static_objects
        rj = obj[..., 0]
        cross = centre * self.col_dyx  # (x dy, y dx)
        across = np.subtract(cross[1], cross[0], cross[0])
        across /= rj  # -1 left .. 1 right
        normal = tcol * self.col_dxy
        normal -= centre
        normal /= rj  # (x y, 2, W) surface normal, car frame
        col_add = self._column_light(tcol)  # (2, W) light, + shade: the offset in the table
        col_add += self._shade(normal, yaw)
        col_atlas = self.across_steps.searchsorted(across, side="right")  # atlas column
        col_atlas *= ATLAS + 2
        col_atlas += obj[..., 2].astype(np.intp)
        # atlas row as a linear function of the pixel's slope: z = cam height + t * slope;
        # where nothing is hit, rows 1000 above any atlas
        a0 = np.where(hit, obj[..., 4], np.float32(1e3))  # cam height x rows per metre
        a1 = obj[..., 3] * hit  # rows per metre
        a1 *= tcol
        # the rows any hit object spans (as a min over columns: division by t > 0 is monotone)
        oz = self.origin[0, 2]
        lo = min(float(-oz / t_min[i]) if t_min[i] < NO_HIT else 1.0 for i in range(2))
        top = np.divide(obj[..., 5], tcol, self._col_f)  # (height - cam height) / t
        band = self._band(lo, float(np.maximum.reduce(top[hit])))
        if band is None:
            return
        zq = np.multiply(a1[:, None, :], self.slope[:, band])  # (2, B, W)
        zq += a0[:, None, :]
        # off the object: the clear rows; clip then truncate = truncate then clip
        zq = zq.clip(-1, ATLAS, out=zq.view(np.int32), casting="unsafe")
        zq += col_atlas[:, None, :]
        mat = self.atlas_index.take(zq, out=zq, mode="wrap")  # table offset, < 0 clear
        mat += col_add[:, None, :]
        # objects are the table's last entries and clear pixels are negative: max draws them
        np.maximum(idx[:, band], mat, out=idx[:, band])

    def _shade(self, normal: np.ndarray, yaw: float) -> np.ndarray:
        """Shade level x N_LIGHT per column (2, W): headlight from the camera, or the sun."""
        if self.night:
            lit = normal * self.col_dxy
            lit = -np.add(lit[0], lit[1], lit[0])
        else:  # float64, as the first renderer's sun was
            c, s = math.cos(yaw), math.sin(yaw)
            lit = normal[0] * (c * self.sun[0] + s * self.sun[1])
            lit += normal[1] * (c * self.sun[1] - s * self.sun[0])
        shade = self.shade_steps[lit.dtype.type].searchsorted(lit, side="right")
        shade *= pal.N_LIGHT
        return shade

    def _column_light(self, d: np.ndarray) -> np.ndarray:
        """Light level per column at distance d (2, W): haze by day, headlight at night."""
        if not self.night:
            return self.haze_steps.searchsorted(d, side="right")
        f = np.minimum(0.02 + 1.1 * (self.col_beam / (1 + (d / 4.0) ** 2)), 1)  # > 0.02
        # f in [0, 1]: the level needs no clip; rint is what np.round does
        return np.rint(f * (pal.N_LIGHT - 1)).astype(np.intp)

    def _band(self, lo: float, hi: float) -> slice | None:
        """The image rows where some column's slope lies in [lo, hi]; None if there are none."""
        if self.row_slopes_fall:
            first = bisect.bisect_left(self.row_neg_min, -hi)
            end = bisect.bisect_right(self.row_neg_max, -lo)
        else:
            rows = np.flatnonzero((self.row_slope_max >= lo) & (self.row_slope_min <= hi))
            first, end = (int(rows[0]), int(rows[-1]) + 1) if rows.size else (0, 0)
        return slice(first, end) if first < end else None


__all__ = ["ATLAS", "BOX_KIND", "CAR_KIND", "CONE_KIND", "SHRUB_KIND", "ObjectPass"]
