"""The renderer's shortcuts give what the plain computation gives: grid, steps, strided RGB."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.sim import Renderer, World
from multinet.sim.render_objects import step_thresholds


@pytest.fixture(scope="module")
def world() -> World:
    return World.generate(1, "night")  # a sidewalk world: slab joints, headlight shading


def _pose(world: World, s: float) -> tuple[float, float, float]:
    x, y = world.point_at(s)
    return float(x), float(y), world.heading_at(s)


def _nearest_by_clipping(world: World, w: np.ndarray) -> np.ndarray:
    """The first renderer's lookup: float32 cell, clipped to the grid (no padding)."""
    f32 = np.float32
    cell = ((w - np.asarray(world.grid_origin, f32)[:, None]) * f32(4.0)).astype(np.int32)
    cx = np.clip(cell[0], 0, world.grid.shape[0] - 1)
    cy = np.clip(cell[1], 0, world.grid.shape[1] - 1)
    return world.grid[cx, cy]


@pytest.mark.parametrize("far", [False, True])
def test_the_padded_grid_reads_what_clipping_to_the_grid_reads(world: World, far: bool) -> None:
    g = Renderer(world).ground
    lo = np.asarray(world.grid_origin)
    hi = lo + np.array(world.grid.shape) * 0.25
    # on the path; at the grid's corners, most ground points off the grid; (far) off the world
    poses = [_pose(world, 33.0), (lo[0] + 0.01, lo[1] + 0.01, 3.6), (hi[0] - 0.01, hi[1], 0.7)]
    if far:
        poses = [(lo[0] - 80.0, lo[1] + 9.0, 0.3), (hi[0] + 500.0, hi[1] + 70.0, -2.0)]
    for x, y, yaw in poses:
        assert (g.safe_x0 < x < g.safe_x1 and g.safe_y0 < y < g.safe_y1) != far  # which path
        c, s = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
        w = np.stack([g.gxy[0] * c - g.gxy[1] * s + np.float32(x), g.gxy[0] * s + g.gxy[1] * c])
        w[1] += np.float32(y)
        np.testing.assert_array_equal(g._nearest(w, x, y), _nearest_by_clipping(world, w))


def test_step_thresholds_give_each_value_its_level() -> None:
    def level(x: np.ndarray) -> np.ndarray:  # a quantiser like the renderer's, float32 all along
        return np.rint((1 - np.exp(x / -55.0)) * 15).astype(np.int32)

    steps = step_thresholds(level, 16, 0.0, 2e4, np.float32)
    x = np.random.default_rng(0).uniform(0, 80, 20000).astype(np.float32)
    below, above = (np.nextafter(steps, np.float32(v)) for v in (-1, 1e5))
    x = np.concatenate([x, steps, below, above, np.float32([0, 1e4])])
    np.testing.assert_array_equal(steps.searchsorted(x, side="right"), level(x))
    assert np.all(level(steps) == np.arange(1, 16)) and np.all(level(below) == np.arange(15))


def test_the_renderers_steps_match_its_quantisers(world: World) -> None:
    p = Renderer(world).objects
    a = np.random.default_rng(1).uniform(-1.2, 1.2, 5000).astype(np.float32)
    a = np.concatenate([a, p.across_steps, np.nextafter(p.across_steps, np.float32(-2))])
    across = ((np.clip(a, -0.999, 0.999) + 1) * 16).astype(np.int32)
    np.testing.assert_array_equal(p.across_steps.searchsorted(a, side="right"), across)
    lit = np.random.default_rng(2).uniform(-1.5, 1.5, 5000)
    shade = np.clip((lit * 0.5 + 0.5) * 8, 0, 7).astype(np.int32)
    np.testing.assert_array_equal(p.shade_steps[np.float64].searchsorted(lit, side="right"), shade)


def test_rgb_is_the_plain_gather_in_new_contiguous_arrays(world: World) -> None:
    r = Renderer(world)
    assert r._strided_rgb
    first = r.render(_pose(world, 20.0), (*world.point_at(22.0), 0.0))
    kept = [img.copy() for img in first]
    idx = r.index_image(_pose(world, 50.0))
    np.testing.assert_array_equal(r._rgb(idx, True), r._rgb(idx, False))
    second = r.render(_pose(world, 50.0))
    for a, b in zip(first, kept, strict=True):  # a later frame leaves an earlier one alone
        np.testing.assert_array_equal(a, b)
    assert all(img.flags.c_contiguous and img.dtype == np.uint8 for img in (*first, *second))
