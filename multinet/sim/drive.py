"""Drives in the simulated world, written as run files: expert runs and autonomous runs.

`drive_expert` records a simulated person driving in one behavioral mode (operation mode
expert). `drive_autonomous` lets a policy drive (any callable from a data moment's images and
the behavioral mode to 20 outputs, e.g. a trained network) while a simulated safety driver
corrects it; the run records who drove each frame, so autonomy % follows from it, and the
correction segments are DAgger data: the expert's commands where the network went wrong.
Both store the world geometry and the car's pose, so a 3D view can draw them later.

Same arguments, same seed: the same bytes (run_id and created are derived from them).
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch

from multinet.modes import BehavioralMode, OperationMode
from multinet.moments import images_to_input
from multinet.runs import RunWriter
from multinet.sim.experts import EXPERT_NOISE, FOLLOW_GAP_M, Expert
from multinet.sim.render import Renderer
from multinet.sim.safety import SafetyConfig, SafetyDriver
from multinet.sim.vehicle import DT, FRAME_RATE, LeadCar, Vehicle
from multinet.sim.world import World
from multinet.trajectory import CameraParams, CarParams

Policy = Callable[[torch.Tensor, int], Sequence[float]]
STEER_INDEX, MOTOR_INDEX = 9, 19  # the 10th steer and 10th motor: what the paper's car actuates
SOURCE = "multinet.sim"


class PolicyError(ValueError):
    """A policy returned something other than 20 finite numbers."""


@dataclass
class Trace:
    """What happened in a drive, frame by frame (for statistics and tests; runs store it too)."""

    pose: list[tuple[float, float, float]] = field(default_factory=list)
    lead: list[tuple[float, float]] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    s: list[float] = field(default_factory=list)
    lat: list[float] = field(default_factory=list)
    steer: list[float] = field(default_factory=list)
    motor: list[float] = field(default_factory=list)
    operation: list[int] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class Episode:
    """One drive's moving parts: world, car, lead car (follow mode only), expert, safety driver."""

    def __init__(
        self,
        world: World,
        mode: BehavioralMode,
        *,
        seed: int,
        start_s: float | None,
        car: CarParams,
        safety: SafetyConfig | None = None,
        noise: float = EXPERT_NOISE,
    ) -> None:
        self.world, self.mode, self.car = world, mode, car
        self.rng = np.random.default_rng([int(seed), int(mode), 0xD21E])
        s0 = float(self.rng.uniform(0, world.length)) if start_s is None else float(start_s)
        side = -1 if self.rng.random() < 0.6 else 1
        start_lat = (
            side * (world.half_width_at(s0) - 0.4) if mode == BehavioralMode.FURTIVE else 0.0
        )
        self.vehicle = Vehicle.on_path(world, s0, start_lat, speed=0.0, car=car)
        self.lead = (
            LeadCar(world, self.rng, s=(s0 + FOLLOW_GAP_M) % world.length)
            if mode == BehavioralMode.FOLLOW
            else None
        )
        self.expert = Expert(world, mode, self.rng, car=car, noise=noise, side=side)
        self.safety = SafetyDriver(world, mode, car=car, config=safety or SafetyConfig())
        self.trace = Trace()

    def set_mode(self, mode: BehavioralMode | int) -> None:
        """Drive on in another behavioral mode; a lead car appears ahead for follow."""
        mode = BehavioralMode(mode)
        self.mode = self.expert.mode = self.safety.mode = mode
        if mode == BehavioralMode.FOLLOW and self.lead is None:
            s, _, _ = self.world.locate(*self.vehicle.pose[:2])
            self.lead = LeadCar(self.world, self.rng, s=(s + FOLLOW_GAP_M) % self.world.length)
        elif mode != BehavioralMode.FOLLOW:
            self.lead = None

    def record(self, steer: float, motor: float, operation: int) -> None:
        x, y, yaw = self.vehicle.pose
        s, lat, _ = self.world.locate(x, y)
        t = self.trace
        t.pose.append((x, y, yaw))
        t.lead.append(self.lead.pose[:2] if self.lead is not None else (math.nan, math.nan))
        t.speed.append(self.vehicle.speed)
        t.s.append(s)
        t.lat.append(lat)
        t.steer.append(steer)
        t.motor.append(motor)
        t.operation.append(operation)

    def advance(self, steer: float, motor: float) -> None:
        self.vehicle.step(steer, motor)
        if self.lead is not None:
            s, _, _ = self.world.locate(*self.vehicle.pose[:2])
            self.lead.step(s)


def simulate(
    world: World,
    mode: BehavioralMode | int,
    *,
    seconds: float,
    seed: int = 0,
    start_s: float | None = None,
    car: CarParams | None = None,
    noise: float = EXPERT_NOISE,
    on_frame: Callable[[Episode], None] | None = None,
) -> Trace:
    """An expert drive without cameras or files: fast, for statistics (about 20,000 frames/s).

    `on_frame(episode)` is called each frame before the expert acts (the privileged
    reference reads the simulator's state there, `multinet.sim.reference`).
    """
    ep = Episode(world, BehavioralMode(mode), seed=seed, start_s=start_s, car=car or CarParams(),
                 noise=noise)
    for _ in range(_frames(seconds)):
        if on_frame is not None:
            on_frame(ep)
        steer, motor = ep.expert.command(ep.vehicle, ep.lead)
        ep.record(steer, motor, OperationMode.EXPERT)
        ep.advance(steer, motor)
    return ep.trace


def drive_expert(
    world: World,
    mode: BehavioralMode | int,
    *,
    seconds: float,
    out_path: str | os.PathLike[str],
    seed: int = 0,
    start_s: float | None = None,
    car: CarParams | None = None,
    camera: CameraParams | None = None,
    jpeg_quality: int = 90,
    overwrite: bool = False,
    noise: float = EXPERT_NOISE,
    switches: Sequence[tuple[float, BehavioralMode | int]] = (),
) -> Path:
    """Record a simulated expert driving `seconds` in one behavioral mode; returns the path.

    `switches` [(second, mode), ...] changes the behavioral mode mid-run, as a person does
    with the remote (each frame is labelled with the mode it was driven in). `noise` scales
    the expert's noise (`multinet.sim.experts.EXPERT_NOISE`).
    """
    car, camera, mode = car or CarParams(), camera or CameraParams(), BehavioralMode(mode)
    ep = Episode(world, mode, seed=seed, start_s=start_s, car=car, noise=noise)
    renderer = Renderer(world, camera)
    at = {_frames(t) if t > 0 else 0: BehavioralMode(m) for t, m in switches}
    with _writer(out_path, world, ep, camera, seed, "expert", jpeg_quality, overwrite) as w:
        for i in range(_frames(seconds)):
            if i in at:
                ep.set_mode(at[i])
            left, right = renderer.render(ep.vehicle.pose, ep.lead.pose if ep.lead else None)
            steer, motor = ep.expert.command(ep.vehicle, ep.lead)
            w.append(
                left,
                right,
                timestamp=i * DT,
                steer=steer,
                motor=motor,
                behavioral=int(ep.mode),
                operation=OperationMode.EXPERT,
            )
            ep.record(steer, motor, OperationMode.EXPERT)
            ep.advance(steer, motor)
        store_world_and_trace(w, world, ep)
    return Path(out_path)


def drive_autonomous(
    world: World,
    policy: Policy,
    mode: BehavioralMode | int,
    *,
    seconds: float,
    out_path: str | os.PathLike[str],
    seed: int = 0,
    start_s: float | None = None,
    safety: SafetyConfig | None = None,
    car: CarParams | None = None,
    camera: CameraParams | None = None,
    jpeg_quality: int = 90,
    overwrite: bool = False,
    policy_name: str | None = None,
    torch_threads: int | None = 1,
    distance_m: float | None = None,
) -> Path:
    """Let `policy` drive for `seconds` with a safety driver correcting it; returns the run's path.

    Each frame the policy gets images_to_input(L(t-1), R(t-1), L(t), R(t)) and the mode index and
    returns 20 numbers (10 steer, 10 motor); the 10th steer and 10th motor are actuated. While
    the safety driver corrects, its commands are actuated and recorded (operation correctional).
    A policy with an `attach(episode)` method is handed the Episode first (privileged policies,
    such as `NoisyExpertPolicy`, read the car's state from it). torch runs on `torch_threads`
    threads meanwhile (None leaves it alone): per-frame tensors are small, and on a busy 2-core
    machine two torch threads measured 150 ms per input against 2 ms for one.
    `distance_m` ends the drive once the car has travelled that far (odometer, metres);
    `seconds` is then the longest it may take (closed-loop evaluation drives routes of a length).
    """
    threads = torch.get_num_threads()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    try:
        return _drive_autonomous(
            world,
            policy,
            mode,
            seconds=seconds,
            out_path=out_path,
            seed=seed,
            start_s=start_s,
            safety=safety,
            car=car,
            camera=camera,
            jpeg_quality=jpeg_quality,
            overwrite=overwrite,
            policy_name=policy_name,
            distance_m=distance_m,
        )
    finally:
        torch.set_num_threads(threads)


def _drive_autonomous(
    world: World,
    policy: Policy,
    mode: BehavioralMode | int,
    *,
    seconds: float,
    out_path: str | os.PathLike[str],
    seed: int,
    start_s: float | None,
    safety: SafetyConfig | None,
    car: CarParams | None,
    camera: CameraParams | None,
    jpeg_quality: int,
    overwrite: bool,
    policy_name: str | None,
    distance_m: float | None = None,
) -> Path:
    camera, mode = camera or CameraParams(), BehavioralMode(mode)
    drive = SteppedDrive(
        world, policy, mode, seed=seed, start_s=start_s, safety=safety, car=car, camera=camera
    )
    ep = drive.episode
    name = policy_name or getattr(policy, "name", type(policy).__name__)
    travelled = 0.0  # metres, for distance_m
    with _writer(
        out_path, world, ep, camera, seed, f"autonomous:{name}", jpeg_quality, overwrite
    ) as w:
        for i in range(_frames(seconds)):
            tick = drive.step()
            w.append(
                tick.left,
                tick.right,
                timestamp=i * DT,
                steer=tick.steer,
                motor=tick.motor,
                behavioral=int(mode),
                operation=tick.operation,
            )
            travelled += abs(ep.vehicle.speed) * DT
            if distance_m is not None and travelled >= distance_m:
                break
        w.set_attrs(takeovers=drive.takeover_attrs(), policy=name)
        store_world_and_trace(w, world, ep)
    return Path(out_path)


@dataclass(frozen=True)
class Tick:
    """One frame of a stepped drive: what the camera saw, who drove, what was actuated."""

    frame: int
    left: np.ndarray  # (H, W, 3) uint8, the left camera at this frame
    right: np.ndarray  # (H, W, 3) uint8
    steer: float  # actuated, in [0, 1]
    motor: float  # actuated, in [0, 1]
    behavioral: BehavioralMode
    operation: OperationMode
    prediction: np.ndarray | None  # (20,) the policy's outputs, when it was asked this frame
    pose: tuple[float, float, float]  # x, y metres, yaw radians: where the frame was seen from
    speed: float  # m/s at this frame
    lead: tuple[float, float] | None  # the lead car's x, y (follow mode)
    takeover: str | None  # why a correction began at this frame, else None


PERSON_TOOK_OVER = "person took over"


class SteppedDrive:
    """An autonomous drive one frame at a time: `drive_autonomous` loops it; a live session
    calls `step` on a clock, with a person's steer and motor when they take over.

    Who drives a frame, first match wins: the person (`step(person=(steer, motor))`, operation
    correctional, or expert with `person_operation`), the safety driver (when `use_safety`),
    the policy. The mode's expert watches every frame (its reaction lag and noise run on), so
    the safety driver can take over at once. `set_mode` switches the behavioral mode mid-drive.
    """

    def __init__(
        self,
        world: World,
        policy: Policy,
        mode: BehavioralMode | int,
        *,
        seed: int,
        start_s: float | None = None,
        safety: SafetyConfig | None = None,
        use_safety: bool = True,
        car: CarParams | None = None,
        camera: CameraParams | None = None,
        predict_always: bool = False,
    ) -> None:
        self.policy, self.use_safety, self.predict_always = policy, use_safety, predict_always
        self.episode = Episode(
            world, BehavioralMode(mode), seed=seed, start_s=start_s, car=car or CarParams(),
            safety=safety,
        )
        if hasattr(policy, "attach"):
            policy.attach(self.episode)  # type: ignore[attr-defined]
        self.renderer = Renderer(world, camera or CameraParams())
        self.frame = 0
        self.person_takeovers: list[tuple[int, str]] = []
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._person = False

    @property
    def mode(self) -> BehavioralMode:
        return self.episode.mode

    def set_mode(self, mode: BehavioralMode | int) -> None:
        """Drive on in another behavioral mode; a lead car appears ahead for follow."""
        self.episode.set_mode(mode)

    def step(
        self,
        person: tuple[float, float] | None = None,
        *,
        person_operation: OperationMode = OperationMode.CORRECTIONAL,
    ) -> Tick:
        """Render, decide who drives, actuate, advance the world by one frame (DT)."""
        ep, i = self.episode, self.frame
        pose, lead = ep.vehicle.pose, ep.lead.pose if ep.lead is not None else None
        left, right = self.renderer.render(pose, lead)
        lp, rp = self._prev if self._prev is not None else (left, right)
        self._prev = (left.copy(), right.copy())
        expert = ep.expert.command(ep.vehicle, ep.lead)  # the person watches all the time
        takeover, prediction = None, None
        images = (lp, rp, left, right)
        if person is not None:
            (steer, motor), op = (_clip(person[0]), _clip(person[1])), person_operation
            if not self._person and op == OperationMode.CORRECTIONAL:
                takeover = PERSON_TOOK_OVER
                self.person_takeovers.append((i, takeover))
            ep.safety.correcting = False  # the person has it; the safety driver looks afresh
            prediction = self._ask(images) if self.predict_always else None
        elif self.use_safety and ep.safety.update(i, ep.vehicle, ep.lead):
            (steer, motor), op = expert, OperationMode.CORRECTIONAL
            if ep.safety.takeovers and ep.safety.takeovers[-1][0] == i:
                takeover = ep.safety.takeovers[-1][1]
            prediction = self._ask(images) if self.predict_always else None
        else:
            prediction = self._ask(images)
            steer, motor = _clip(prediction[STEER_INDEX]), _clip(prediction[MOTOR_INDEX])
            op = OperationMode.AUTONOMOUS
        self._person = person is not None
        speed = ep.vehicle.speed
        ep.record(steer, motor, op)
        ep.advance(steer, motor)
        self.frame += 1
        lead_xy = (float(lead[0]), float(lead[1])) if lead is not None else None
        return Tick(i, left, right, steer, motor, ep.mode, op, prediction, pose, speed, lead_xy,
                    takeover)

    def _ask(self, images: tuple[np.ndarray, ...]) -> np.ndarray:
        return _outputs(self.policy(images_to_input(*images), int(self.episode.mode)))  # (20,)

    def takeover_attrs(self) -> list[dict[str, Any]]:
        """Every takeover, the safety driver's and the person's, in frame order, for the run."""
        both = sorted(self.episode.safety.takeovers + self.person_takeovers)
        return [{"frame": f, "reason": r} for f, r in both]


def _clip(value: float) -> float:
    return float(min(max(float(value), 0.0), 1.0))


def _outputs(out: Sequence[float]) -> np.ndarray:
    """A policy's answer as (20,) float64, or PolicyError when it is not 20 finite numbers."""
    values = np.asarray(
        out.detach().cpu() if isinstance(out, torch.Tensor) else out, dtype=np.float64
    )
    values = values.reshape(-1)
    if values.size != 20 or not np.isfinite(values).all():
        raise PolicyError(
            f"a policy must return 20 finite numbers (10 steer, 10 motor), got {values.size} "
            f"values{'' if np.isfinite(values).all() else ' with NaN or inf'}"
        )
    return values


def _frames(seconds: float) -> int:
    if not seconds > 0:
        raise ValueError(f"seconds must be positive, got {seconds}")
    return max(1, round(seconds * FRAME_RATE))


def run_identity(*parts: Any) -> tuple[str, str]:
    """A run_id and a creation time derived from the drive's arguments: same seed, same bytes."""
    digest = hashlib.sha256(repr(parts).encode()).hexdigest()
    minutes = int(digest[:6], 16) % (365 * 24 * 60)
    created = datetime(2019, 1, 7, tzinfo=timezone.utc) + timedelta(minutes=minutes)
    return digest[:32], created.isoformat(timespec="seconds")


def _writer(
    out_path: str | os.PathLike[str],
    world: World,
    ep: Episode,
    camera: CameraParams,
    seed: int,
    kind: str,
    jpeg_quality: int,
    overwrite: bool,
) -> RunWriter:
    run_id, created = run_identity(world.seed, world.condition.name, int(ep.mode), seed, kind)
    return RunWriter(
        out_path,
        height=camera.height,
        width=camera.width,
        jpeg_quality=jpeg_quality,
        frame_rate=FRAME_RATE,
        source=SOURCE,
        overwrite=overwrite,
        run_id=run_id,
        created=created,
        attrs=sim_attrs(world, ep, camera, seed, kind),
    )


def sim_attrs(
    world: World, ep: Episode, camera: CameraParams, seed: int, kind: str
) -> dict[str, Any]:
    """The root attributes of a simulated run (docs/SIMULATOR.md): car, camera, world, drive."""
    return {
        "car": ep.car.to_attrs(),
        "camera": camera.to_attrs(),
        "condition": world.condition.name,
        "world_seed": int(world.seed),
        "surface": world.surface,
        "drive_seed": int(seed),
        "drive": kind,
    }


def store_world_and_trace(w: RunWriter, world: World, ep: Episode) -> None:
    """Store the world geometry and the per-frame pose, lead position and speed with the run."""
    for name, data in world.to_datasets().items():
        w.add_dataset(name, data, {"units": "metres, world frame"})
    t = ep.trace.arrays()
    w.add_dataset("sim/pose", t["pose"].astype(np.float32), {"units": "x, y metres; yaw radians"})
    w.add_dataset("sim/lead", t["lead"].astype(np.float32), {"units": "x, y metres; NaN: no lead"})
    w.add_dataset("sim/speed", t["speed"].astype(np.float32), {"units": "m/s"})


__all__ = [
    "Episode",
    "MOTOR_INDEX",
    "Policy",
    "PolicyError",
    "PERSON_TOOK_OVER",
    "STEER_INDEX",
    "SteppedDrive",
    "Tick",
    "Trace",
    "drive_autonomous",
    "drive_expert",
    "run_identity",
    "sim_attrs",
    "simulate",
    "store_world_and_trace",
]
