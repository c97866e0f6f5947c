"""Benchmark route sets: fixed, seeded, named and versioned, so autonomy compares across days.

A route set gives each behavioral mode its own list of routes (world seed, condition, start
point, drive seed), all driven for the same number of seconds. Two results compare when their
route sets' `fingerprint`s agree: it covers the routes and the geometry of the worlds they run
on, so a change of the world generator shows as a new fingerprint rather than a silent shift.
Change a set's routes only with a new version.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from multinet.modes import BEHAVIORAL_NAMES, parse_behavioral


class RouteSetError(ValueError):
    """An unknown route set, or one with no routes; the message names the choices."""


@dataclass(frozen=True)
class Route:
    """Where one drive starts and with which seed; every model drives the same ones."""

    index: int
    world_seed: int
    condition: str
    start_s: float  # metres along the path
    seed: int

    @property
    def name(self) -> str:
        return f"r{self.index:02d}"


@dataclass(frozen=True)
class RouteSet:
    """`routes` routes per mode of `seconds` each, over `worlds` and `conditions` in turn."""

    name: str
    version: int
    routes: int
    seconds: float
    worlds: tuple[int, ...]
    conditions: tuple[str, ...]
    seed: int = 0

    @property
    def label(self) -> str:
        return f"{self.name}-v{self.version}"

    def for_mode(self, mode: str, length_of: Callable[[int, str], float]) -> list[Route]:
        """The mode's routes; `length_of(world_seed, condition)` is that world's loop length.

        Start points are spread around each world's loop with a seeded jitter, and the
        condition turns with the mode, so each mode meets every condition over its routes.
        """
        m = BEHAVIORAL_NAMES.index(parse_behavioral(mode).name.lower())
        rng = np.random.default_rng([self.seed, self.version, m, 0x7007E])
        out = []
        for k in range(self.routes):
            world = self.worlds[k % len(self.worlds)]
            condition = self.conditions[(k + m) % len(self.conditions)]
            fraction = (k + float(rng.uniform(0.0, 1.0))) / self.routes
            start = round(fraction * length_of(world, condition), 1)
            out.append(Route(k, world, condition, start, int(rng.integers(0, 2**31))))
        return out

    def describe(self) -> dict:
        return {"name": self.name, "version": self.version, "label": self.label,
                "routes_per_mode": self.routes, "seconds": self.seconds,
                "worlds": list(self.worlds), "conditions": list(self.conditions)}


ROUTE_SETS: dict[str, RouteSet] = {
    s.name: s for s in (
        # the benchmark: 8 routes x 60 s per mode, four worlds, every lighting and ground
        RouteSet("bench", 1, 8, 60.0, (0, 1, 2, 3),
                 ("day", "evening", "night", "day-wet", "evening-mud", "night-wet", "day-mud",
                  "evening-wet")),
        # the tests' and the Evaluate tab's quick look: 4 routes x 15 s per mode
        RouteSet("short", 1, 4, 15.0, (0, 1), ("day", "evening", "night", "day-wet")),
        # the smallest that makes an interval: 2 routes x 5 s per mode (the `smoke` preset)
        RouteSet("smoke", 1, 2, 5.0, (0,), ("day", "evening")),
    )
}


def route_set(name: str) -> RouteSet:
    """The route set of that name (RouteSetError naming the choices)."""
    try:
        found = ROUTE_SETS[name]
    except KeyError:
        raise RouteSetError(f"unknown route set {name!r}; choose from "
                            f"{', '.join(ROUTE_SETS)}") from None
    if found.routes < 1:
        raise RouteSetError(f"route set {name!r} has no routes")
    return found


def fingerprint(routes: dict[str, list[Route]], world_digests: dict[tuple[int, str], str]
                ) -> str:
    """A digest of every mode's routes and the geometry of the worlds they drive."""
    h = hashlib.sha256()
    for mode in sorted(routes):
        for r in routes[mode]:
            h.update(repr((mode, r.index, r.world_seed, r.condition, r.start_s, r.seed)).encode())
            h.update(world_digests[(r.world_seed, r.condition)].encode())
    return h.hexdigest()[:16]


__all__ = ["ROUTE_SETS", "Route", "RouteSet", "RouteSetError", "fingerprint", "route_set"]
