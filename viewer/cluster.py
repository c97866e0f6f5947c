"""`--ray ADDRESS`: the independent units of a command as Ray tasks, when one machine is not enough.

`experiment` (a trial x kind training, then a route x model x mode drive), `evaluate --drive`
(a drive), `sensitivity` (a model on a run) and `health` (a run's histograms, then its report)
hand their units, plain functions of `multinet/`, to `Cluster.map`, which runs each as a Ray
task with declared resources (one GPU for a training on a cluster that has GPUs, one CPU
otherwise), retries a task whose worker died (`MAX_RETRIES`), cancels every task when the job
is cancelled (SIGTERM to the job's process), and counts finished tasks on a tqdm bar, which the
job card shows as the job's progress. Workers read runs and models from the paths they are
given, so a cluster needs the workspace on a shared file system at the same path; only this
process writes result files, atomically, as without Ray. Ray is imported here only: without
`--ray` the commands run in-process exactly as before. docs/CLUSTER.md has the how and the why.

ADDRESS: `local` starts a private Ray on 127.0.0.1 with no dashboard and this machine's cores;
`auto` joins the cluster `ray start` made on this machine; anything else is a cluster's address
(`HOST:6379`, or `ray://HOST:10001` for Ray Client). A Ray that this process already started
(`ray.init`, as the tests do) is used as it is and left running.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from viewer.commands import CommandError

EXTRA = "cluster"  # pyproject.toml's optional dependency that brings Ray
MAX_RETRIES = 3  # a task whose worker process died (OOM-killed, node lost) runs again
LOCAL = "local"
JOB_ADDRESSES = (LOCAL,)  # what a server job may ask for (viewer.job_args.check_ray)


def add_ray_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the independent units as Ray tasks: local (a private Ray on "
                        "127.0.0.1), auto (this machine's `ray start`) or a cluster's address; "
                        "runs and models must be on a path every worker reads (docs/CLUSTER.md)")


def import_ray() -> Any:
    """Ray, or one line naming the extra that installs it."""
    try:
        import ray
    except ImportError:
        raise CommandError(f"--ray needs Ray: pip install 'multinet-view[{EXTRA}]'") from None
    return ray


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Cluster:
    """A connection to Ray for one command; `map` runs units as tasks."""

    def __init__(self, address: str) -> None:
        self.address = address
        self.ray = import_ray()
        self._owned = False
        self.gpus = 0.0

    def __enter__(self) -> Cluster:
        ray = self.ray
        if not ray.is_initialized():
            try:
                if self.address == LOCAL:  # loopback, no dashboard, Ray's token auth on
                    os.environ.setdefault("RAY_AUTH_MODE", "token")  # (2.61's default)
                    ray.init(address="local", num_cpus=_cores(), include_dashboard=False,
                             _node_ip_address="127.0.0.1", log_to_driver=False,
                             logging_level="WARNING")
                else:
                    ray.init(address=self.address, log_to_driver=False, logging_level="WARNING")
            except (ConnectionError, ValueError, RuntimeError) as e:
                raise CommandError(f"--ray {self.address}: {str(e).splitlines()[0]}") from None
            self._owned = True
        self.gpus = float(ray.cluster_resources().get("GPU", 0.0))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._owned:
            self.ray.shutdown()

    def map(self, fn: Callable[..., Any], units: Sequence[tuple], *, gpu: bool = False,
            desc: str | None = None) -> Iterator[tuple[int, Any]]:
        """fn(*unit) for every unit as a Ray task; yields (index, result) as each finishes.

        gpu: the unit wants a GPU (a training): one GPU per task when the cluster has any,
        else one CPU. A task's exception is raised here as Ray raises it (a subclass of the
        original, so the command's `except` still catches it).
        """
        from tqdm import tqdm

        ray = self.ray
        resources = {"num_gpus": 1, "num_cpus": 1} if gpu and self.gpus else {"num_cpus": 1}
        remote = ray.remote(max_retries=MAX_RETRIES, **resources)(fn)
        refs = [remote.remote(*unit) for unit in units]
        index = {ref: i for i, ref in enumerate(refs)}
        pending = list(refs)
        label = desc or getattr(fn, "__name__", "task")
        # a bar of the command's own (experiment's trials, the drives) already counts these
        # tasks as they finish: a second one would count them twice in the job's progress
        counted = any(not b.disable for b in list(tqdm._instances))
        bar = None if counted else tqdm(total=len(refs), desc=f"ray {label}", unit="task",
                                        dynamic_ncols=True)
        try:
            with _cancel_on_sigterm(ray, pending):
                while pending:
                    done, rest = ray.wait(pending, num_returns=1)
                    pending[:] = rest
                    for ref in done:
                        result = ray.get(ref)
                        if bar is not None:
                            bar.update(1)
                        yield index[ref], result
        finally:
            if bar is not None:
                bar.close()


@contextmanager
def _cancel_on_sigterm(ray: Any, pending: list) -> Iterator[None]:
    """A job cancelled from the page gets SIGTERM: cancel the tasks still pending, then exit
    128 + SIGTERM, as a process ended by the signal reports itself.

    The handler runs inside `ray.wait` (Ray checks for signals while it waits), and Ray turns
    any SystemExit raised there into one of its own with exit code 1, a plain failure to
    whoever reads the code; so the signal is noted and the exit raised again here.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def on_term(signum: int, frame: object) -> None:
        got.append(signum)
        for ref in list(pending):
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - Ray's own processes may be ending too (the group)
                break
        raise SystemExit(128 + signum)

    before = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    except SystemExit:
        if not got:
            raise
        print(f"cancelled (signal {got[0]}): {len(pending)} Ray tasks", file=sys.stderr,
              flush=True)
        raise SystemExit(128 + got[0]) from None
    finally:
        signal.signal(signal.SIGTERM, before)


def absolute_workspace(args: argparse.Namespace) -> None:
    """With --ray, the workspace as an absolute path: every path a task is given (runs,
    models, drives) then means the same on a worker, whose working directory is not ours."""
    if getattr(args, "ray", None) is not None and isinstance(getattr(args, "workspace", None),
                                                               Path):
        args.workspace = args.workspace.resolve()


@contextmanager
def maybe_cluster(args: argparse.Namespace) -> Iterator[Cluster | None]:
    """The command's Cluster when --ray was given, else None: the command runs in-process."""
    address = getattr(args, "ray", None)
    if address is None:
        yield None
        return
    with Cluster(address) as cluster:
        yield cluster


__all__ = ["EXTRA", "JOB_ADDRESSES", "MAX_RETRIES", "Cluster", "absolute_workspace",
           "add_ray_argument", "import_ray", "maybe_cluster"]
