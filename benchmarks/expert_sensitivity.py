"""The experts' own mode sensitivity: how far apart direct and furtive take the car at step 10.

    python benchmarks/expert_sensitivity.py WORKSPACE [--every 3] [--modes direct,furtive]

For every simulated run of WORKSPACE/runs, each mode's expert drives on from the recorded state
at every `--every`-th frame (multinet.sim.expert_counterfactual) and the distances come from
multinet.counterfactual, the code `multinet-view sensitivity` measures a model with. Issue 23
asks that MultiNet's median direct-furtive distance be at least half of the experts' (the
figure printed last, over every run's frames pooled).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from multinet.counterfactual import pair_name, run_sensitivity
from multinet.runs import Run
from multinet.sim.expert_counterfactual import ExpertCounterfactualError, expert_mode_values
from multinet.trajectory import run_geometry


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("workspace", type=Path)
    p.add_argument("--every", type=int, default=3, help="every n-th frame (3)")
    p.add_argument("--modes", default="direct,furtive")
    a = p.parse_args()
    modes = a.modes.split(",")
    t0, pooled = time.perf_counter(), []
    print(f"| run | moments | median m ({pair_name(tuple(modes[:2]))}) | 90th percentile m |")
    print("|---|---:|---:|---:|")
    for path in sorted((a.workspace / "runs").glob("*.h5")):
        with Run(path) as r:
            n, geometry = len(r), run_geometry(r, 1)
        frames = np.arange(1, n - 11, a.every)
        try:
            values = expert_mode_values(path, modes, frames)
        except ExpertCounterfactualError as e:
            print(f"| {path.stem} | skipped: {e} | | |")
            continue
        metres = run_sensitivity(values, modes, geometry).pair_m[:, 0]
        metres = metres[np.isfinite(metres)]
        pooled.append(metres)
        print(f"| {path.stem} | {len(metres)} | {np.median(metres):.3f} | "
              f"{np.percentile(metres, 90):.3f} |")
    allm = np.concatenate(pooled) if pooled else np.zeros(0)
    if allm.size:
        print(f"| all | {allm.size} | {np.median(allm):.3f} | {np.percentile(allm, 90):.3f} |")
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
