"""The generated world: deterministic, within the issue's sizes, queries that agree."""

from __future__ import annotations

import numpy as np
import pytest

from multinet.sim import Condition, World, WorldError


@pytest.fixture(scope="module")
def world() -> World:
    return World.generate(3)


def test_same_seed_same_world_other_seed_other_world(world: World) -> None:
    again = World.generate(3, "night-wet")  # conditions do not change the geometry
    np.testing.assert_array_equal(world.centerline, again.centerline)
    np.testing.assert_array_equal(world.shrubs, again.shrubs)
    assert not np.array_equal(world.centerline[:100], World.generate(4).centerline[:100])


def test_path_width_and_curves_are_within_the_issue(world: World) -> None:
    width = 2 * world.half_width
    assert width.min() >= 1.5 and width.max() <= 3.0
    radius = 1 / np.abs(world.curvature).max()
    assert radius >= 3.5  # a winding path, not a hairpin
    assert (np.abs(world.curvature) > 1 / 20).mean() > 0.03  # and it does wind
    assert world.surface in ("sidewalk", "trail")


def test_obstacles_stand_on_the_path_and_shrubs_beside_it(world: World) -> None:
    assert len(world.obstacles) >= 4
    hw = world.half_width[world.index_at(world.obstacle_s)]
    assert (np.abs(world.obstacle_lat) < hw).all()
    lined = np.isfinite(world.shrub_edge)
    assert 0.2 < lined.any(axis=1).mean() < 0.95  # shrub-lined stretches and open ones
    assert (
        np.abs(world.shrub_edge[lined]) > np.repeat(world.half_width[:, None], 2, 1)[lined]
    ).all()


def test_locate_inverts_point_at(world: World) -> None:
    for s, lat in [(10.0, 0.0), (55.5, 0.7), (200.0, -1.2), (world.length - 1.0, 2.5)]:
        x, y = world.point_at(s, lat)
        s2, lat2, _ = world.locate(x, y)
        assert s2 == pytest.approx(s, abs=0.03) and lat2 == pytest.approx(lat, abs=0.03)


def test_conditions_parse_and_bad_names_say_what_is_allowed() -> None:
    assert Condition.parse("night-wet") == Condition("night", "wet")
    assert Condition.parse("wet").name == "day-wet"
    assert Condition.parse("Evening-Muddy").name == "evening-mud"
    with pytest.raises(WorldError, match="night-wet"):
        Condition.parse("foggy")
