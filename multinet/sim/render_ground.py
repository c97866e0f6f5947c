"""The ground pass of the renderer: every ground pixel's table index, for one car pose.

The camera is fixed to the car and the ground is flat, so each pixel's ground point in the car
frame is known once. A frame moves those points into the world, asks the world's nearest-sample
grid where they are relative to the path, and quantises that into small integers (path blend,
fine texture, patch, light) that index the ground part of `palette.build_table`.

Why it is written this way: on the 2-core machine a numpy call on the ~21,000 ground points of a
stereo pair costs ~3 us of overhead plus its data, so the pass keeps its scratch from frame to
frame, stacks x with y (and the two textures) into one call where the arithmetic allows, and
keeps masked writes out (they cost 5x more where the mask is ragged). The float32 arithmetic is
the same, step by step and in the same order, as the first renderer's, so its pixels are the same
to the bit (tests/unit/sim: same seed, same bytes; sample_data/runs stays reproducible).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from multinet.sim import palette as pal
from multinet.sim.world import GRID_RES, World

DETAIL_PER_M = 66.6  # texels per metre of the fine ground texture (1.5 cm texels)
PATCH_PER_M = 5.0  # texels per metre of the coarse patch texture (grass vs dirt, puddles)


def _f32(value: float) -> np.ndarray:
    """A float32 constant as a 0-d array: the cheapest scalar operand of a ufunc call."""
    return np.array(value, dtype=np.float32)


class GroundPass:
    """Table indices of the rows holding ground, as one dense block (2, R, W) per frame.

    The block's few pixels that see no ground (beyond max_distance, on its top row) get a
    stand-in point 1 m ahead; `off_ground` lists them so the caller puts the background back.
    """

    def __init__(
        self,
        world: World,
        detail: np.ndarray,
        patch: np.ndarray,
        ground: np.ndarray,
        points: tuple[np.ndarray, np.ndarray],
        inv_soft: np.ndarray,
        fade: np.ndarray,
        light: np.ndarray,
    ) -> None:
        """ground (2, H, W) which pixels see the ground; points, inv_soft, fade, light: theirs.

        detail (512 x 512,) and patch (256 x 256,) float32: the tileable textures.
        """
        self.sidewalk = world.surface == "sidewalk"
        rows = np.flatnonzero(ground.any(axis=(0, 2)))
        lo, hi = (int(rows[0]), int(rows[-1]) + 1) if rows.size else (0, 0)
        self.rows = slice(lo, hi)
        mask = ground[:, lo:hi].reshape(-1)  # (P,) of the block, P = 2 R W
        n = mask.size
        block = np.zeros(ground.shape, dtype=bool)
        block[:, lo:hi] = True
        self.off_ground = np.flatnonzero(block & ~ground)  # flat frame positions
        self.gxy = np.empty((2, n), dtype=np.float32)  # car-frame ground points, metres
        self.gxy[0], self.gxy[1] = 1.0, 0.0
        self.gxy[0, mask], self.gxy[1, mask] = points
        self.inv_soft, self.fade = np.ones(n, np.float32), np.zeros(n, np.float32)
        light_all = np.zeros(n, np.int32)
        self.inv_soft[mask], self.fade[mask], light_all[mask] = inv_soft, fade, light
        self.light_blend = (light_all * pal.N_BLEND).astype(np.int16)  # light, then blend
        self._samples(world)
        self._textures(detail, patch)
        reach = float(np.hypot(*self.gxy.astype(np.float64)).max()) if n else 0.0
        self._grid(world, reach + 1.0)
        self._v = SimpleNamespace(  # per-frame scratch, few so that they stay in cache
            xy=np.empty((2, 1), np.float32), w=np.empty((2, n), np.float32),
            ab=np.empty((2, 2, n), np.float32), lat=np.empty(n, np.float32),
            f1=np.empty(n, np.float32), i1=np.empty(n, np.int32), i2=np.empty((2, n), np.int32),
            bq=np.empty(n, np.int16), dq=np.empty(n, np.int16), s1=np.empty(n, np.int16),
            b1=np.empty(n, bool),
        )  # fmt: skip
        self._k = {name: _f32(v) for name, v in _CONSTANTS.items()}

    def _samples(self, world: World) -> None:
        """What a ground point needs of its nearest centreline sample, one gather: (5 or 6, M).

        x, y, tangent x, y, half width, and on a sidewalk the arc length + 1200 m (positive, a
        multiple of the slab length).
        """
        rows = [world.centerline[:, 0], world.centerline[:, 1], *world.tangent.T]
        rows.append(world.half_width)
        if self.sidewalk:
            rows.append(world.s + 1200.0)
        table = np.stack([np.asarray(r).astype(np.float32) for r in rows])
        self.sample_xy, self.sample_t, self.sample_hw = table[0:2], table[2:4], table[4]
        self.sample_s = table[5] if self.sidewalk else None

    def _textures(self, detail: np.ndarray, patch: np.ndarray) -> None:
        self.textures = np.concatenate([detail, patch])  # patch texels follow the detail ones
        self.detail_size = detail.size
        self.tex_scale = np.array([DETAIL_PER_M, PATCH_PER_M], np.float32).reshape(2, 1, 1)
        self.tex_mask = np.array([511, 255], np.int32).reshape(2, 1, 1)
        self.tex_bits = np.array([9, 8], np.int32).reshape(2, 1)

    def _grid(self, world: World, reach: float) -> None:
        """The world's nearest-sample grid, edge-padded by `reach` metres on every side.

        A ground point off the grid takes the nearest edge cell (a clip). With the padding, the
        edge cells' copies stand where clipped points land, so a frame whose car is on the grid
        needs no clip: cell index + pad reads the same sample as the clip did. The padded grid
        is rolled so that the flat index x ny + y (down to -offset, read with wrap) lands on
        padded cell (x + pad, y + pad): the offset is added once, here.
        """
        grid = world.grid.astype(np.int16 if len(world.s) < 32000 else np.int32)
        self.pad = pad = int(math.ceil(reach / GRID_RES)) + 2
        self.grid_ny = world.grid.shape[1] + 2 * pad
        offset = pad * self.grid_ny + pad
        self.grid = np.roll(np.pad(grid, pad, mode="edge").reshape(-1), -offset)
        self.grid_origin = np.asarray(world.grid_origin, dtype=np.float32).reshape(2, 1)
        self.cell_lo = np.full((2, 1), -pad, dtype=np.int32)
        self.cell_hi = (np.array(world.grid.shape) - 1 + pad).astype(np.int32).reshape(2, 1)
        lo = np.asarray(world.grid_origin, dtype=np.float64)
        hi = lo + np.array(world.grid.shape) * GRID_RES
        slack = (pad - 2) * GRID_RES - reach  # >= 0: how far the car may be off the grid
        (self.safe_x0, self.safe_y0), (self.safe_x1, self.safe_y1) = lo - slack, hi + slack

    def __call__(self, x: float, y: float, yaw: float, block: np.ndarray) -> None:
        """Write the block's table indices (2, R, W) for the car at (x, y, yaw)."""
        v, k = self._v, self._k
        c, s = np.float32(math.cos(yaw)), np.float32(math.sin(yaw))
        w, a, b = v.w, v.ab[0], v.ab[1]  # (2, P) each
        np.multiply(self.gxy, c, a)  # gx c, gy c
        np.multiply(self.gxy, s, b)  # gx s, gy s
        np.subtract(a[0], b[1], w[0])
        np.add(b[0], a[1], w[1])
        v.xy[0, 0], v.xy[1, 0] = x, y
        w += v.xy  # world metres
        nearest = self._nearest(w, x, y)  # (P,) nearest centreline sample
        r = self.sample_xy.take(nearest, axis=1, out=a, mode="wrap")
        r = np.subtract(w, r, r)  # (2, P) from the sample
        t = self.sample_t.take(nearest, axis=1, out=b, mode="wrap")  # path direction there
        tmp = np.multiply(r[1], t[0], v.f1)
        lat = np.multiply(r[0], t[1], v.lat)
        lat = np.subtract(tmp, lat, lat)  # metres left of the centre
        absl = np.abs(lat, lat)
        edge = self.sample_hw.take(nearest, out=v.f1, mode="wrap")
        edge = np.subtract(absl, edge, edge)
        edge *= self.inv_soft  # > 0 outside the path, in pixel footprints
        blend = np.subtract(k["half"], edge, edge)
        blend.clip(0.0, 1.0, out=blend)
        blend *= k["blend_levels"]
        bq = np.add(blend, k["half"], v.bq, casting="unsafe")  # truncated, as astype does
        if self.sidewalk:  # joints between 1.2 m slabs
            along = self.sample_s.take(nearest, out=v.f1, mode="wrap")
            along += np.multiply(r[0], t[0], r[0])
            along += np.multiply(r[1], t[1], r[1])
            slab = np.multiply(along, k["slab"], v.i1, casting="unsafe")
            slab &= 63
            keep = np.greater_equal(slab, 2, v.b1)
        else:  # two worn tracks
            rut = np.abs(np.subtract(absl, k["rut_at"], v.f1), v.f1)
            rut = np.less(rut, k["rut_half_width"], v.b1)
        detail, patch = self._textures_at(w)  # (P,) each: fine texture in [-1, 1], patch level
        dq = np.multiply(detail, self.fade, v.f1)
        dq = np.add(dq, k["detail_mid"], v.dq, casting="unsafe")  # 1..11; 0 is kept for joints
        if self.sidewalk:
            dq *= keep  # a joint: level 0
        else:  # branch-free arithmetic: masked writes cost 5x more where the mask is ragged
            dq -= np.multiply(np.right_shift(dq, 1, v.s1), rut, v.s1)  # darker
        patch += np.multiply(detail, k["patch_detail"], v.f1)
        # clip then truncate = truncate then clip (the bounds are integers)
        pq = patch.clip(0, pal.N_PATCH - 1, out=v.s1, casting="unsafe")
        out = np.add(self.light_blend, bq, v.bq)  # table order: light, blend, detail, patch
        out *= pal.N_DETAIL
        out += dq
        out *= pal.N_PATCH
        np.add(out.reshape(block.shape), pq.reshape(block.shape), block)

    def _nearest(self, w: np.ndarray, x: float, y: float) -> np.ndarray:
        """Nearest centreline sample (P,) of world points w (2, P), from the padded grid."""
        v = self._v
        cell = np.subtract(w, self.grid_origin, v.ab[0])
        cell = np.multiply(cell, self._k["per_cell"], v.i2, casting="unsafe")
        if not (self.safe_x0 < x < self.safe_x1 and self.safe_y0 < y < self.safe_y1):
            np.clip(cell, self.cell_lo, self.cell_hi, out=cell)  # far off the world: clip
        flat = np.multiply(cell[0], self.grid_ny, v.i1)
        flat += cell[1]
        return self.grid.take(flat, mode="wrap")

    def _textures_at(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both tileable textures at world points w (2, P), one gather from their concatenation.

        Fine detail: 512 x 512 texels of 1/DETAIL_PER_M metres; patch: 256 x 256 of 1/PATCH_PER_M.
        """
        v = self._v
        scaled = np.multiply(w, self.tex_scale, v.ab)  # (2 textures, 2, P)
        texel = np.add(scaled, self._k["texel_offset"], v.ab.view(np.int32), casting="unsafe")
        texel &= self.tex_mask
        flat = np.left_shift(texel[:, 1], self.tex_bits, v.i2)  # (2, P)
        flat |= texel[:, 0]
        flat[1] += self.detail_size
        both = self.textures.take(flat, out=v.ab[0], mode="wrap")
        return both[0], both[1]


_CONSTANTS = {
    "half": 0.5,
    "blend_levels": pal.N_BLEND - 1,
    "detail_mid": 6.5,  # the middle of the detail levels 1..11
    "slab": 64 / 1.2,  # slab phase units per metre (1.2 m slabs, 2 of 64 units are the joint)
    "rut_at": 0.3,  # metres either side of the centre
    "rut_half_width": 0.06,
    "patch_detail": 0.6,  # how much the fine texture roughens patch edges
    "per_cell": 1 / GRID_RES,
    "texel_offset": 65536.0,  # keeps texel coordinates positive, so truncation is a floor
}

__all__ = ["DETAIL_PER_M", "PATCH_PER_M", "GroundPass"]
