"""Importer tests: the committed fixture recordings, imported once per session into a workspace."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
sys.path.insert(0, str(FIXTURES / "make_fixtures"))

import recording_spec as spec  # noqa: E402  (the values the fixture generators wrote)

from multinet.importers import (  # noqa: E402
    LinearMap,
    RosbagOptions,
    plan_donkeycar,
    plan_rosbag,
)

BAGS = {
    "car_ros1": (FIXTURES / "car_ros1.bag", RosbagOptions()),
    "car_ros2_sqlite": (FIXTURES / "car_ros2_sqlite",
                        RosbagOptions(steer_range=LinearMap(1000, 2000),
                                      motor_range=LinearMap(1000, 2000))),
    "car_ros2_mcap": (FIXTURES / "car_ros2_mcap", RosbagOptions()),
}


@pytest.fixture(scope="session")
def fixture_spec():
    return spec


@pytest.fixture(scope="session")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every fixture imported with default options: run name -> path."""
    runs = tmp_path_factory.mktemp("workspace") / "runs"
    out: dict[str, Path] = {}
    for tub in ("tub_v2", "tub_v1"):
        for plan in plan_donkeycar(FIXTURES / tub, runs):
            out[plan.path.stem] = plan.write(None).path
    for name, (bag, opts) in BAGS.items():
        out[name] = plan_rosbag(bag, runs, options=opts).write(None).path
    return out


@pytest.fixture
def tub_copy(tmp_path: Path):
    """copy('tub_v2') -> a writable copy of a fixture tub, to damage."""

    def _copy(name: str) -> Path:
        dst = tmp_path / "src" / name
        shutil.copytree(FIXTURES / name, dst)
        return dst

    return _copy
