"""Exporter tests: runs recorded by the simulator, rewritten with every operation mode, a
behavioral switch and a label edit, so an export has something to lose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multinet.labels import apply_edit, load_labels
from multinet.modes import BehavioralMode, OperationMode
from multinet.runs import Run, RunWriter
from multinet.sim.drive import drive_expert
from multinet.sim.world import World

E, A, C = int(OperationMode.EXPERT), int(OperationMode.AUTONOMOUS), \
    int(OperationMode.CORRECTIONAL)
# run 0: 45 frames; expert, the network, a correction, the network again
OPERATION_0 = [E] * 15 + [A] * 15 + [C] * 8 + [A] * 7
BEHAVIORAL_0 = [0] * 30 + [1] * 15
EDIT_0 = (10, 20, int(BehavioralMode.FURTIVE))  # a person relabelled frames 10..19


def _rewrite(src: Path, dst: Path, operation: list[int], behavioral: list[int]) -> Path:
    """The simulated drive's frames and controls, with the given modes."""
    with Run(src) as run, RunWriter(dst, frame_rate=run.frame_rate, source="test") as w:
        for k in range(len(run)):
            w.append(run.frame(k, "left"), run.frame(k, "right"),
                     timestamp=float(run.timestamps[k]), steer=float(run.steer[k]),
                     motor=float(run.motor[k]), behavioral=behavioral[k],
                     operation=operation[k])
    return dst


@pytest.fixture(scope="session")
def sim_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two runs in a workspace's runs/: one with every mode and a label edit, one plain."""
    tmp = tmp_path_factory.mktemp("sim")
    world = World.generate(0)
    a = drive_expert(world, BehavioralMode.DIRECT, seconds=1.5, out_path=tmp / "a.h5", seed=1)
    b = drive_expert(world, BehavioralMode.FOLLOW, seconds=1.0, out_path=tmp / "b.h5", seed=2)
    runs = tmp / "ws" / "runs"
    first = _rewrite(a, runs / "mixed.h5", OPERATION_0, BEHAVIORAL_0)
    with Run(b) as run:
        n = len(run)
    second = _rewrite(b, runs / "plain.h5", [E] * n, [1] * n)
    with Run(first) as run:
        apply_edit(run, *EDIT_0, version=load_labels(run).version)
    return [first, second]


@pytest.fixture(scope="session")
def effective(sim_runs) -> list[np.ndarray]:
    from multinet.labels import effective_behavioral

    out = []
    for p in sim_runs:
        with Run(p) as run:
            out.append(effective_behavioral(run))
    return out
