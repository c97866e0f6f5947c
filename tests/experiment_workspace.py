"""A tiny real workspace for the experiment's tests: one simulated expert run per mode (the
real simulator and RunWriter), short enough that the smoke preset trains and drives in minutes.
"""

from __future__ import annotations

from pathlib import Path

from multinet.modes import BehavioralMode
from multinet.sim import World, drive_expert

# the smoke preset on these runs, as a command line after `multinet-view`
SMOKE_ARGS = ["--preset", "smoke", "--segment-frames", "60", "--val-fraction", "0.25"]


def make_experiment_workspace(root: Path, seconds: float = 12.0) -> Path:
    """root/runs/<mode>.h5 for every mode, on world 0 (the route sets' first world)."""
    world = World.generate(0)
    (root / "runs").mkdir(parents=True, exist_ok=True)
    for k, mode in enumerate(BehavioralMode):
        out = root / "runs" / f"{mode.name.lower()}.h5"
        drive_expert(world, mode, seconds=seconds, out_path=out, seed=k, start_s=40.0 * k,
                     jpeg_quality=60)
    return root
