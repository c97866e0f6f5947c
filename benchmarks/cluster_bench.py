"""`experiment --ray` against in-process on the test's tiny experiment, and Ray's start-up cost.

tests/unit/viewer/test_cluster.py holds that the tiny experiment (tests/experiment_workspace:
TINY_EXPERIMENT, 2 trials x MultiNet and MTL x 2 epochs of 12 moments, one thread each)
gives the same numbers on a local Ray as in-process; how long each takes is measured here, as
a wall-clock assert fails on a loaded machine and proves nothing. In one process, one after
the other, on the same workspace:

  in-process   multinet-view experiment WS TINY_EXPERIMENT --name here
  warm Ray     the same with --ray, on a Ray this process started before (a cluster's Ray;
               its workers still start, and import torch, for the run's first tasks)
  --ray local  the same, the command starting and stopping its own private Ray

and Ray's own overhead on this machine: ray.init (2 CPUs, 127.0.0.1, no dashboard, as
`--ray local` and the tests start it), the first task (a worker process starting), a task
after that, ray.shutdown.

    python benchmarks/cluster_bench.py [--repeat 1] [--cpus 2]

Prints each time, its ratio to in-process, and whether the numbers were identical.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _experiment(ws: Path, name: str, *ray: str) -> None:
    """One run of the tiny experiment through the real CLI, its output swallowed."""
    from tests.experiment_workspace import TINY_EXPERIMENT
    from viewer.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = main(["experiment", str(ws), *TINY_EXPERIMENT, "--name", name, *ray])
    if code != 0:
        raise SystemExit(f"experiment {name} exited {code}")


def _ray_init(ray: object, cpus: int) -> None:
    ray.init(address="local", num_cpus=cpus, include_dashboard=False,  # type: ignore[attr-defined]
             _node_ip_address="127.0.0.1", log_to_driver=False, logging_level="WARNING")


def ray_overhead(cpus: int, tasks: int = 20) -> dict[str, float]:
    """Seconds: ray.init, the first task, one task after it (mean of `tasks`), ray.shutdown."""
    import ray

    out = {"init": _timed(lambda: _ray_init(ray, cpus))}

    @ray.remote(num_cpus=1)
    def nothing(i: int) -> int:
        return i

    out["first task"] = _timed(lambda: ray.get(nothing.remote(0)))
    out["a task after"] = _timed(lambda: ray.get([nothing.remote(i) for i in range(tasks)])) / tasks
    out["shutdown"] = _timed(ray.shutdown)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=1, help="runs of each way (the median is kept)")
    p.add_argument("--cpus", type=int, default=2, help="the warm Ray's CPUs (2, as the tests)")
    args = p.parse_args()

    import ray

    import multinet.experiment  # noqa: F401 - imports paid before the first timing
    import multinet.train  # noqa: F401
    from tests.experiment_workspace import experiment_numbers, make_tiny_workspace

    times: dict[str, list[float]] = {"in-process": [], "warm Ray": [], "--ray local": []}
    with tempfile.TemporaryDirectory() as tmp:
        ws = make_tiny_workspace(Path(tmp) / "ws")
        for r in range(args.repeat):
            times["in-process"].append(_timed(lambda r=r: _experiment(ws, f"here{r}")))
            _ray_init(ray, args.cpus)
            times["warm Ray"].append(_timed(lambda r=r: _experiment(ws, f"warm{r}", "--ray",
                                                                    "local")))
            ray.shutdown()
            times["--ray local"].append(_timed(lambda r=r: _experiment(ws, f"local{r}", "--ray",
                                                                       "local")))
        here = experiment_numbers(ws, "here0")
        same = all(experiment_numbers(ws, f"{way}{r}") == here for way in ("warm", "local")
                   for r in range(args.repeat))
    base = statistics.median(times["in-process"])
    print(f"tiny experiment (tests/experiment_workspace.TINY_EXPERIMENT), median of "
          f"{args.repeat}:")
    for way, ts in times.items():
        t = statistics.median(ts)
        each = ", ".join(f"{x:.1f}" for x in ts)
        print(f"  {way:12s} {t:7.1f} s   x{t / base:.2f} of in-process   (each: {each} s)")
    start = statistics.median(times["--ray local"]) - statistics.median(times["warm Ray"])
    print(f"  --ray local minus warm Ray (the command's own Ray start and stop): {start:.1f} s")
    print(f"  numbers identical to in-process: {'yes' if same else 'NO'}")
    print(f"Ray's overhead ({args.cpus} CPUs, 127.0.0.1, no dashboard):")
    for what, s in ray_overhead(args.cpus).items():
        print(f"  {what:13s} {s:7.3f} s")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
