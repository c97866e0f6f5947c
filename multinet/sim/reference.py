"""The privileged reference: how much of the 10th-step command the simulator's state explains.

A network sees only the camera; this predictor is given what the camera can at best show
(the bends ahead, the lead car's gap and speed, the shrub edges, obstacles, the car's own speed,
offset and heading on the path) and learns the expert's 10th-step steer and motor from it. Its
validation MSE over the mode's constant (the training mean) bounds what a camera-driven net can
hope for: what it leaves is the expert's noise, reaction lag and hidden intentions. Held-out
worlds validate it, so it is a ratio on places it has not seen (docs/SIMULATOR.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from multinet.modes import BEHAVIORAL_NAMES
from multinet.sim.drive import Episode, simulate
from multinet.sim.experts import EXPERT_NOISE
from multinet.sim.world import World

AHEAD_M = np.arange(0.0, 6.01, 0.5)  # where the curvature ahead is read, metres along the path
EDGE_AHEAD_M = np.arange(0.0, 3.01, 0.5)
OBSTACLE_AHEAD_M = 7.0
N_STEPS = 10  # the 10th step is what the car actuates and the validation loss scores


def state_features(ep: Episode) -> np.ndarray:
    """The simulator's state at this frame, as what a camera could see of it: (F,) float64."""
    w, v = ep.world, ep.vehicle
    s, lat, _ = w.locate(*v.pose[:2])
    heading = math.remainder(v.pose[2] - w.heading_at(s), 2 * math.pi)
    idx = w.index_at(s + AHEAD_M)
    edges = w.shrub_edge[w.index_at(s + EDGE_AHEAD_M)]  # (7, 2) left, right; NaN: open
    present = np.isfinite(edges)
    edge = np.where(present, edges - lat, 0.0)  # relative to the car
    obstacle = [OBSTACLE_AHEAD_M, 0.0, 0.0]
    for j in w.obstacles_between(s - 0.5, s + OBSTACLE_AHEAD_M):
        ds = (w.obstacle_s[j] - s + 0.5) % w.length - 0.5
        if ds < obstacle[0]:
            obstacle = [ds, float(w.obstacle_lat[j]) - lat, float(w.obstacles[j, 2])]
    lead = [0.0, 0.0, 0.0, 0.0]
    if ep.lead is not None:
        lead = [1.0, (ep.lead.s - s) % w.length, ep.lead.speed, ep.lead.lat - lat]
    return np.concatenate([
        [v.speed, lat, heading, w.half_width_at(s), w.half_width_at(s) - abs(lat)],
        w.curvature[idx],
        edge.reshape(-1), present.reshape(-1).astype(float),
        obstacle, lead,
    ])


def collect(world: World, mode: int, *, seconds: float, seed: int,
            noise: float = EXPERT_NOISE) -> tuple[np.ndarray, np.ndarray]:
    """One expert drive: state features at t (N, F) and the 10th-step steer, motor (N, 2)."""
    rows: list[np.ndarray] = []
    trace = simulate(world, mode, seconds=seconds, seed=seed, noise=noise,
                     on_frame=lambda ep: rows.append(state_features(ep)))
    x = np.stack(rows)
    y = np.stack([trace.steer, trace.motor], axis=1)
    return x[:-N_STEPS], y[N_STEPS:]


@dataclass
class ReferenceResult:
    """Per mode: the reference's validation MSE, the constant's, and their ratio."""

    mode: str
    mse: float
    constant: float
    steer_std: float
    motor_std: float
    train_rows: int
    val_rows: int

    @property
    def ratio(self) -> float:
        return self.mse / self.constant


def fit_mlp(x: np.ndarray, y: np.ndarray, *, steps: int = 1500, seed: int = 0) -> nn.Module:
    """A small MLP (F -> 64 -> 64 -> 2) on standardized inputs and targets, full batch Adam."""
    torch.manual_seed(seed)
    mx, sx = x.mean(0), x.std(0) + 1e-6
    my, sy = y.mean(0), y.std(0) + 1e-9
    xt = torch.as_tensor((x - mx) / sx, dtype=torch.float32)
    yt = torch.as_tensor((y - my) / sy, dtype=torch.float32)
    net = nn.Sequential(nn.Linear(x.shape[1], 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(),
                        nn.Linear(64, 2))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3, weight_decay=1e-4)
    for _ in range(steps):
        opt.zero_grad()
        loss = ((net(xt) - yt) ** 2).mean()
        loss.backward()
        opt.step()
    scale = (torch.as_tensor(mx), torch.as_tensor(sx), torch.as_tensor(my), torch.as_tensor(sy))

    class Fitted(nn.Module):
        def forward(self, a: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                z = torch.as_tensor((a - scale[0].numpy()) / scale[1].numpy(), dtype=torch.float32)
                return net(z).double().numpy() * scale[3].numpy() + scale[2].numpy()

    return Fitted()


def reference(train_worlds: Sequence[int], val_worlds: Sequence[int], *, seconds: float = 60.0,
              noise: float = EXPERT_NOISE, steps: int = 1500) -> list[ReferenceResult]:
    """Fit per mode on drives of the training worlds, score on the held-out worlds."""
    out = []
    for mode, name in enumerate(BEHAVIORAL_NAMES):
        parts = {}
        for split, seeds in (("train", train_worlds), ("val", val_worlds)):
            xs, ys = zip(*(collect(World.generate(w), mode, seconds=seconds, seed=w, noise=noise)
                           for w in seeds), strict=True)
            parts[split] = np.concatenate(xs), np.concatenate(ys)
        (xt, yt), (xv, yv) = parts["train"], parts["val"]
        model = fit_mlp(xt, yt, steps=steps)
        mse = float(((model(xv) - yv) ** 2).mean())  # the mean over steer and motor, as val loss
        constant = float(((yt.mean(0) - yv) ** 2).mean())
        out.append(ReferenceResult(name, mse, constant, float(yv[:, 0].std()),
                                   float(yv[:, 1].std()), len(xt), len(xv)))
    return out


__all__ = ["ReferenceResult", "collect", "fit_mlp", "reference", "state_features"]
