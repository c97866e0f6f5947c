"""Closed-loop evaluation: trained networks drive the simulated world; autonomy % per mode.

The paper's headline number is autonomy on the car: the network drives, a person walks behind
it and corrects it when it goes wrong, and autonomy % = (1 - correction time / elapsed time)
x 100. Here each model drives every behavioral mode over the same routes (a route is a start
point on one generated world, a drive seed and a length in metres), the simulated safety
driver corrects it (operation mode correctional), and each drive is written as a run file, so
the viewer replays it with its correction segments. Autonomy is reported per model and mode as
the mean over routes with a 95% t confidence interval (`multinet.evaluate.mean_ci`), and
pooled (all correction time over all elapsed time).

A car that stands still is never corrected, so autonomy alone flatters a model that does not
move: each drive also reports the distance it covered and whether it finished its route.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from multinet.checkpoints import ModelInfo, load_predictor
from multinet.evaluate import delta_loss_percent, mean_ci
from multinet.modes import (
    BEHAVIORAL_NAMES,
    OPERATION_NAMES,
    OperationMode,
    autonomy_percent,
    correction_segments,
    frame_durations,
    parse_behavioral,
)
from multinet.predict import ModeMap, ModeMapError
from multinet.route_sets import Route, fingerprint, route_set
from multinet.runs import Run, list_runs

DRIVE_FOLDERS = ("drives", "dagger")  # under runs/: closed-loop drives, not recorded data
Policy = Callable[[object, int], Sequence[float]]
OnEvent = Callable[[dict], None]
# runs fn(*args) for each args tuple, yielding (index, result) as each finishes: the seam an
# execution engine (viewer/cluster.py: Ray tasks) plugs into; None runs the units here in order
MapUnits = Callable[..., Iterable[tuple[int, Any]]]


class ClosedLoopError(ValueError):
    """A closed-loop request that cannot run as given; the message names the value and fix."""


@dataclass(frozen=True)
class DriveConfig:
    """Which routes every model drives, in which modes, and how each drive ends."""

    modes: tuple[str, ...] = BEHAVIORAL_NAMES
    routes: int = 5  # start points spread evenly around the world's loop
    distance_m: float | None = 100.0  # a route's length; None: drive `seconds`
    seconds: float = 120.0  # a drive's longest time (its exact time when distance_m is None)
    world_seed: int = 0  # the sample workspace's first world
    condition: str = "day"
    seed: int = 0  # drive seeds: lead car, experts' noise, safety driver
    jpeg_quality: int = 60  # as the sample workspace's runs
    confidence: float = 0.95
    route_set: str | None = None  # a benchmark route set (multinet.route_sets): replaces
    # routes, distance_m, seconds, world_seed and condition with the set's own

    def __post_init__(self) -> None:
        object.__setattr__(self, "modes", tuple(self.modes))
        for m in self.modes:
            parse_behavioral(m)  # ValueError naming the choices
        if self.routes < 1:
            raise ValueError(f"routes must be >= 1, got {self.routes}")
        if self.distance_m is not None and not self.distance_m > 0:
            raise ValueError(f"distance_m must be positive (or None), got {self.distance_m}")
        if not self.seconds > 0:
            raise ValueError(f"seconds must be positive, got {self.seconds}")
        if not 0 < self.confidence < 1:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence}")
        if self.route_set is not None:
            chosen = route_set(self.route_set)  # RouteSetError (a ValueError) naming the sets
            object.__setattr__(self, "distance_m", None)
            object.__setattr__(self, "seconds", chosen.seconds)

    def to_dict(self) -> dict:
        return {**asdict(self), "modes": list(self.modes)}


def make_routes(config: DriveConfig, world_length: float) -> list[Route]:
    """config.routes start points evenly spaced around a loop of `world_length` metres."""
    return [Route(k, config.world_seed, config.condition, k * world_length / config.routes,
                  config.seed * 1000 + k) for k in range(config.routes)]


@dataclass
class RoutePlan:
    """Every mode's routes, the worlds they drive (made once each) and the routes' fingerprint."""

    routes: dict[str, list[Route]]
    worlds: dict[tuple[int, str], object] = field(repr=False)
    fingerprint: str
    route_set: dict | None  # the set's name, version, label ... (None: --routes N)

    def world(self, route: Route) -> object:
        return self.worlds[(route.world_seed, route.condition)]

    def describe(self) -> dict:
        return {**(self.route_set or {"label": "routes"}), "fingerprint": self.fingerprint,
                "routes": {m: [asdict(r) for r in rs] for m, rs in self.routes.items()}}


def plan_routes(config: DriveConfig) -> RoutePlan:
    """The routes of every mode in config.modes: the route set's, or `routes` evenly spaced."""
    import hashlib

    from multinet.sim import World

    worlds: dict[tuple[int, str], object] = {}

    def world(seed: int, condition: str) -> World:
        key = (seed, condition)
        if key not in worlds:
            worlds[key] = World.generate(seed, condition)
        return worlds[key]  # type: ignore[return-value]

    if config.route_set is None:
        length = world(config.world_seed, config.condition).length
        routes = {m: make_routes(config, length) for m in config.modes}
        described = None
    else:
        chosen = route_set(config.route_set)
        routes = {m: chosen.for_mode(m, lambda s, c: world(s, c).length) for m in config.modes}
        described = chosen.describe()
    digests = {k: hashlib.sha256(w.centerline.tobytes() + w.shrub_edge.tobytes()  # type: ignore
                                 + w.obstacles.tobytes()).hexdigest()[:16]
               for k, w in worlds.items()}
    return RoutePlan(routes, worlds, fingerprint(routes, digests), described)


@dataclass
class DriveResult:
    """One drive: a model in a mode on a route, and what the safety driver had to do."""

    model: str
    kind: str
    mode: str
    route: str
    path: str
    autonomy: float | None  # percent; None when no frame was autonomous or correctional
    elapsed_s: float  # time the network was in charge or being corrected
    corrected_s: float
    corrections: int  # correction segments
    distance_m: float  # odometer
    finished: bool  # reached the route's distance (always True for timed drives)
    sim_s: float  # simulated seconds (frames / 30)
    wall_s: float  # wall-clock seconds the drive took
    world: str = ""  # "world SEED CONDITION"
    takeovers: list = field(default_factory=list)  # [{"frame", "reason"}] of the safety driver


def autonomy_of_run(path: Path) -> dict:
    """Autonomy %, elapsed and corrected seconds and correction segments of a run file."""
    with Run(path) as run:
        names = run.operation_names
        op = np.array([OPERATION_NAMES.index(names[i]) for i in run.operation], dtype=np.int64)
        t = run.timestamps
        speed = run.dataset("sim/speed")
        takeovers = list(run.attrs.get("takeovers") or [])
    dur = frame_durations(t)
    trial = (op == OperationMode.AUTONOMOUS) | (op == OperationMode.CORRECTIONAL)
    return {
        "autonomy": autonomy_percent(op, t),
        "elapsed_s": float(dur[trial].sum()),
        "corrected_s": float(dur[op == OperationMode.CORRECTIONAL].sum()),
        "corrections": len(correction_segments(op)),
        "frames": int(op.size),
        "distance_m": float(np.abs(speed).sum() / 30.0) if speed is not None else math.nan,
        "takeovers": [{"frame": int(d["frame"]), "reason": str(d["reason"])} for d in takeovers
                      if isinstance(d, dict) and "frame" in d and "reason" in d],
    }


def model_policy(info: ModelInfo, device: str = "cpu") -> Policy:
    """A drive policy from a saved model; it takes the BehavioralMode index the sim passes."""
    base = load_predictor(info, device).as_policy()
    mode_map = ModeMap(info.modes, info.name)

    def policy(images: object, mode: int) -> Sequence[float]:
        try:
            (own,) = mode_map.require(np.array([mode]), "this drive")
        except ModeMapError as e:
            raise ClosedLoopError(str(e)) from None
        return base(images, int(own))

    return policy


def drive_route(policy: Policy, name: str, kind: str, mode: str, route: Route, out: Path,
                config: DriveConfig, world: object | None = None) -> DriveResult:
    """One drive written to `out` (replaced if there), and its autonomy."""
    from multinet.sim import World, drive_autonomous

    world = world or World.generate(route.world_seed, route.condition)
    world_name = f"world {route.world_seed} {route.condition}"
    seconds = config.seconds
    t0 = time.perf_counter()
    drive_autonomous(world, policy, parse_behavioral(mode), seconds=seconds, out_path=out,
                     seed=route.seed, start_s=route.start_s, jpeg_quality=config.jpeg_quality,
                     overwrite=True, policy_name=name, distance_m=config.distance_m)
    wall = time.perf_counter() - t0
    stats = autonomy_of_run(out)
    # a distance drive that ended before its time limit reached the end of its route
    finished = config.distance_m is None or stats["frames"] < round(seconds * 30)
    return DriveResult(
        model=name, kind=kind, mode=mode, route=route.name, path=str(out),
        autonomy=stats["autonomy"], elapsed_s=stats["elapsed_s"],
        corrected_s=stats["corrected_s"], corrections=stats["corrections"],
        distance_m=stats["distance_m"], finished=finished, sim_s=stats["frames"] / 30.0,
        wall_s=wall, world=world_name, takeovers=stats["takeovers"])


@dataclass
class Driver:
    """A model ready to drive: its name, kind, modes and policy."""

    name: str
    kind: str
    modes: list[str]
    policy: Policy = field(repr=False)
    source: str | ModelInfo | None = field(default=None, repr=False)  # what a remote worker
    # rebuilds the policy from (a reference's name or the model): policies do not travel


def policy_of(source: str | ModelInfo, device: str = "cpu") -> Policy:
    """The policy a Driver's source names: a reference driver's, or a saved model's."""
    if isinstance(source, str):
        return reference_drivers([source])[0].policy
    return model_policy(source, device)


def drive_task(source: str | ModelInfo, device: str, name: str, kind: str, mode: str,
               route: Route, out: Path, config: DriveConfig) -> DriveResult:
    """One drive on a worker: the policy rebuilt from its source, the world from its seed.

    It writes the drive's own run file (under the shared drives folder, one file per task);
    the driver process writes every result file.
    """
    return drive_route(policy_of(source, device), name, kind, mode, route, out, config)


REFERENCES = ("constant", "expert")  # drivers that are not saved models, to calibrate against
CONSTANT_SPEED_MPS = 1.5  # the constant reference: straight ahead at a walking pace


def reference_drivers(names: Sequence[str]) -> list[Driver]:
    """The calibration's ends: `constant` (straight ahead at CONSTANT_SPEED_MPS, whatever it
    sees: what a network that learnt nothing does) and `expert` (the mode's own simulated
    expert driving, privileged: it reads the car's state; the rules must leave it near 100 %).
    """
    from multinet.sim import ConstantPolicy, NoisyExpertPolicy
    from multinet.trajectory import CarParams, speed_to_motor

    out = []
    for name in names:
        if name == "constant":
            motor = float(speed_to_motor(CONSTANT_SPEED_MPS, CarParams()))
            policy: Policy = ConstantPolicy(0.5, motor)
        elif name == "expert":
            policy = NoisyExpertPolicy(drift=0.0, seed=0)
        else:
            raise ClosedLoopError(f"unknown reference driver {name!r}; choose from "
                                  f"{', '.join(REFERENCES)}")
        out.append(Driver(name, "reference", list(BEHAVIORAL_NAMES), policy, name))
    return out


def drive_models(drivers: Sequence[Driver], config: DriveConfig, out_dir: Path,
                 on_event: OnEvent | None = None, map_units: MapUnits | None = None,
                 device: str = "cpu") -> list[DriveResult]:
    """Every driver in every mode it knows over the same routes; runs go to out_dir.

    Events: {"type": "drive", "done": k, "total": n, "result": {...}} after each drive
    (k = 0 with result None before the first, so progress shows from the start).
    map_units: run the drives as `drive_task`s elsewhere (each Driver needs its `source`);
    the results come back in the plan's order whatever order they finish in.
    """
    routes = plan_routes(config)
    plan = [(d, m, r) for d in drivers for m in config.modes if m in d.modes
            for r in routes.routes[m]]
    if not plan:
        raise ClosedLoopError(f"no model knows any of the modes {list(config.modes)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    if on_event is not None:
        on_event({"type": "drive", "done": 0, "total": len(plan), "result": None})
    if map_units is not None:
        return _drive_mapped(plan, config, out_dir, on_event, map_units, device)
    results = []
    for k, (d, mode, route) in enumerate(plan):
        out = out_dir / f"{d.name}-{mode}-{route.name}.h5"
        result = drive_route(d.policy, d.name, d.kind, mode, route, out, config,
                             routes.world(route))
        results.append(result)
        if on_event is not None:
            on_event({"type": "drive", "done": k + 1, "total": len(plan),
                      "result": asdict(result)})
    return results


def _drive_mapped(plan: list, config: DriveConfig, out_dir: Path, on_event: OnEvent | None,
                  map_units: MapUnits, device: str) -> list[DriveResult]:
    if any(d.source is None for d, _, _ in plan):
        raise ClosedLoopError("a driver without a source cannot drive on another machine")
    units = [(d.source, device, d.name, d.kind, mode, route,
              out_dir / f"{d.name}-{mode}-{route.name}.h5", config) for d, mode, route in plan]
    results: dict[int, DriveResult] = {}
    for i, result in map_units(drive_task, units):
        results[i] = result
        if on_event is not None:
            on_event({"type": "drive", "done": len(results), "total": len(plan),
                      "result": asdict(result)})
    return [results[i] for i in range(len(plan))]


def summarize(results: Sequence[DriveResult], confidence: float = 0.95) -> list[dict]:
    """Per model and mode: autonomy mean and CI over routes, pooled autonomy, distances.

    One row per (model, mode), in the order first seen: {"model", "kind", "mode", "n",
    "mean", "low", "high", "pooled", "corrections", "distance_m", "finished", "autonomy"}.
    """
    groups: dict[tuple[str, str], list[DriveResult]] = {}
    for r in results:
        groups.setdefault((r.model, r.mode), []).append(r)
    rows = []
    for (model, mode), drives in groups.items():
        values = [d.autonomy for d in drives if d.autonomy is not None]
        mean, low, high = mean_ci(values, confidence)
        elapsed = sum(d.elapsed_s for d in drives)
        rows.append({
            "model": model, "kind": drives[0].kind, "mode": mode, "n": len(values),
            "mean": mean, "low": low, "high": high,
            "pooled": (1 - sum(d.corrected_s for d in drives) / elapsed) * 100 if elapsed
            else None,
            "corrections": sum(d.corrections for d in drives),
            "distance_m": float(np.mean([d.distance_m for d in drives])),
            "finished": sum(d.finished for d in drives),
            "autonomy": [d.autonomy for d in drives],
        })
    return rows


def realtime_factor(results: Sequence[DriveResult]) -> float:
    """Simulated seconds per wall-clock second over all drives (rendering, network, writing)."""
    wall = sum(r.wall_s for r in results)
    return sum(r.sim_s for r in results) / wall if wall > 0 else math.nan


def delta_loss(validation: Sequence[dict]) -> dict[str, float | None]:
    """ΔLoss% per mode (and "overall") of the first MTL model against the first MultiNet.

    validation: `multinet.evaluate.evaluate_model` results. Empty when either kind is absent.
    """
    multinet = next((v for v in validation if v["kind"] == "multinet"), None)
    mtl = next((v for v in validation if v["kind"] == "mtl"), None)
    if multinet is None or mtl is None:
        return {}
    out: dict[str, float | None] = {}
    for mode, loss in multinet["val_loss_per_mode"].items():
        other = mtl["val_loss_per_mode"].get(mode)
        out[mode] = None if loss is None or other is None else delta_loss_percent(other, loss)
    if multinet["val_loss"] is not None and mtl["val_loss"] is not None:
        out["overall"] = delta_loss_percent(mtl["val_loss"], multinet["val_loss"])
    return out


def data_runs(workspace: Path) -> list[Path]:
    """The workspace's recorded runs: runs/ without the closed-loop folders (drives, dagger)."""
    folder = Path(workspace) / "runs"
    skip = [folder / d for d in DRIVE_FOLDERS]
    return [p for p in list_runs(folder) if not any(p.is_relative_to(s) for s in skip)]


__all__ = [
    "CONSTANT_SPEED_MPS",
    "DRIVE_FOLDERS",
    "REFERENCES",
    "ClosedLoopError",
    "DriveConfig",
    "DriveResult",
    "Driver",
    "Route",
    "RoutePlan",
    "autonomy_of_run",
    "data_runs",
    "delta_loss",
    "drive_models",
    "drive_task",
    "drive_route",
    "make_routes",
    "model_policy",
    "plan_routes",
    "policy_of",
    "reference_drivers",
    "realtime_factor",
    "summarize",
]
