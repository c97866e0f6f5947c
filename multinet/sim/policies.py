"""Policies for autonomous drives that are not networks: weak drivers, to exercise the safety
driver and to make correction segments for the sample workspace and the tests.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from multinet.modes import BehavioralMode, OperationMode, autonomy_percent
from multinet.sim.drive import Episode
from multinet.sim.experts import Expert, Smooth
from multinet.sim.safety import SafetyConfig
from multinet.sim.vehicle import DT
from multinet.sim.world import World
from multinet.trajectory import CarParams

Command = Callable[[Episode], tuple[float, float]]  # a privileged driver: state -> steer, motor


class NoisyExpertPolicy:
    """A privileged, deliberately weak policy: the mode's expert plus a slow steering drift.

    It reads the car's state from the Episode it is attached to (`drive_autonomous` calls
    `attach`), so it ignores the images. The drift (Ornstein-Uhlenbeck, `drift` standard
    deviation in steer units, `tau_s` correlation) now and then carries the car off the path
    or towards an obstacle, and the safety driver corrects it.
    """

    name = "noisy-expert"

    def __init__(self, *, drift: float = 0.12, tau_s: float = 2.0, seed: int = 0) -> None:
        self.drift, self.tau_s, self.seed = drift, tau_s, seed
        self._episode: Episode | None = None

    def attach(self, episode: Episode) -> None:
        rng = np.random.default_rng([self.seed, 0xBAD])
        self._episode = episode
        self._expert = Expert(
            episode.world, episode.mode, rng, car=episode.car, side=episode.expert.side
        )
        self._noise = Smooth(self.drift, self.tau_s, rng)

    def __call__(self, images: torch.Tensor, mode: int) -> Sequence[float]:
        if self._episode is None:
            raise RuntimeError(
                "NoisyExpertPolicy reads the car's state: pass it to drive_autonomous"
            )
        ep = self._episode
        steer, motor = self._expert.command(ep.vehicle, ep.lead)
        steer = float(np.clip(steer + self._noise.step(DT), 0, 1))
        return [steer] * 10 + [motor] * 10


class ConstantPolicy:
    """Always the same steer and motor: e.g. steer 0.0 drives off the path to the left."""

    def __init__(self, steer: float, motor: float) -> None:
        self.steer, self.motor = float(steer), float(motor)
        self.name = f"constant-{self.steer:g}-{self.motor:g}"

    def __call__(self, images: torch.Tensor, mode: int) -> Sequence[float]:
        return [self.steer] * 10 + [self.motor] * 10


@dataclass
class BlindDrive:
    """What the safety driver did in a drive without cameras: who drove each frame, and why."""

    operation: np.ndarray  # (N,) OperationMode per frame
    takeovers: list[tuple[int, str]]

    @property
    def autonomy(self) -> float | None:
        return autonomy_percent(self.operation, np.arange(self.operation.size) * DT)

    def corrections_s(self) -> list[float]:
        """Each correction's length in seconds, in order."""
        op = self.operation == OperationMode.CORRECTIONAL
        edges = np.flatnonzero(np.diff(np.concatenate([[0], op.astype(np.int8), [0]])))
        return [(b - a) * DT for a, b in zip(edges[::2], edges[1::2], strict=True)]


def blind_drive(world: World, mode: BehavioralMode | int, command: Command | None, *,
                seconds: float, seed: int = 0, start_s: float | None = None,
                safety: SafetyConfig | None = None) -> BlindDrive:
    """A privileged driver (None: the mode's own expert) under the safety driver, no cameras.

    Thousands of frames a second: it checks the safety rules themselves (the expert must score
    about 100 %, a car outside a mode's band must be taken over) without rendering or a network.
    """
    ep = Episode(world, BehavioralMode(mode), seed=seed, start_s=start_s, car=CarParams(),
                 safety=safety)
    n = max(1, round(seconds / DT))
    operation = np.empty(n, dtype=np.int64)
    for i in range(n):
        expert = ep.expert.command(ep.vehicle, ep.lead)  # the person watches all the time
        if ep.safety.update(i, ep.vehicle, ep.lead):
            steer, motor, operation[i] = *expert, OperationMode.CORRECTIONAL
        else:
            steer, motor = command(ep) if command is not None else expert
            operation[i] = OperationMode.AUTONOMOUS
        ep.record(steer, motor, int(operation[i]))
        ep.advance(steer, motor)
    return BlindDrive(operation, list(ep.safety.takeovers))


__all__ = ["BlindDrive", "Command", "ConstantPolicy", "NoisyExpertPolicy", "blind_drive"]
