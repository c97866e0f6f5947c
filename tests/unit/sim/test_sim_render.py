"""The renderer: a stereo pair of the right size in which the path is where it should be."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.sim import Renderer, World
from multinet.sim.palette import look_for
from multinet.trajectory import CameraParams, project_to_image


def _pose(world: World, s: float) -> tuple[float, float, float]:
    x, y = world.point_at(s)
    return float(x), float(y), world.heading_at(s)


@pytest.fixture(scope="module")
def world() -> World:
    return World.generate(1)  # a sidewalk world


def test_stereo_pair_shape_determinism_and_disparity(world: World) -> None:
    r = Renderer(world)
    left, right = r.render(_pose(world, 40.0))
    assert left.shape == right.shape == (94, 168, 3) and left.dtype == np.uint8
    again = Renderer(World.generate(1)).render(_pose(world, 40.0))
    np.testing.assert_array_equal(left, again[0])
    assert not np.array_equal(left, right)


def test_image_size_is_configurable(world: World) -> None:
    left, _ = Renderer(world, CameraParams(width=84, height=47)).render(_pose(world, 40.0))
    assert left.shape == (47, 84, 3)


def _colour_at(img: np.ndarray, car_xy: tuple[float, float]) -> np.ndarray:
    uv, ok = project_to_image(np.array([car_xy]))
    assert ok[0]
    u, v = int(uv[0, 0]), int(uv[0, 1])
    return img[v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3).mean(0)


def test_path_pixels_look_like_path_and_grass_like_grass(world: World) -> None:
    s = next(
        s
        for s in np.arange(5.0, 300.0, 2.0)
        if not np.isfinite(world.shrub_edge[world.index_at(s)]).any()
        and world.max_curvature(s, 6.0) < 0.05
    )  # an open, straight stretch
    left, _ = Renderer(world).render(_pose(world, s))
    look = look_for(world.condition, world.surface)
    hw = world.half_width_at(s + 2.5)
    on_path = _colour_at(left, (2.5, 0.0))
    on_grass = _colour_at(left, (2.5, hw + 0.6))
    for colour, near, far in ((on_path, look.path, look.grass), (on_grass, look.grass, look.path)):
        assert np.linalg.norm(colour - near) < np.linalg.norm(colour - far)


def test_night_is_darker_than_day_and_conditions_differ(world: World) -> None:
    pose = _pose(world, 60.0)
    means = {
        c: Renderer(World.generate(1, c)).render(pose)[0].mean()
        for c in ("day", "evening", "night", "day-wet", "evening-mud")
    }
    assert means["night"] < 0.6 * means["day"]
    assert len({round(m, 1) for m in means.values()}) == len(means)


def test_lead_car_is_drawn_where_it_is(world: World) -> None:
    r = Renderer(world)
    pose = _pose(world, 60.0)
    lx, ly = world.point_at(62.0)
    with_lead, _ = r.render(pose, (lx, ly, 0.0))
    without, _ = r.render(pose)
    changed = np.argwhere((with_lead != without).any(axis=2))
    assert changed.size > 0
    x, y, yaw = pose
    fx = np.cos(yaw) * (lx - x) + np.sin(yaw) * (ly - y)
    fy = np.cos(yaw) * (ly - y) - np.sin(yaw) * (lx - x)
    uv, _ = project_to_image(np.array([[fx, fy, 0.1]]))
    assert abs(changed[:, 1].mean() - uv[0, 0]) < 6 and abs(changed[:, 0].mean() - uv[0, 1]) < 6
