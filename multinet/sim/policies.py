"""Policies for autonomous drives that are not networks: weak drivers, to exercise the safety
driver and to make correction segments for the sample workspace and the tests.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from multinet.sim.drive import Episode
from multinet.sim.experts import Expert, Smooth
from multinet.sim.vehicle import DT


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


__all__ = ["ConstantPolicy", "NoisyExpertPolicy"]
