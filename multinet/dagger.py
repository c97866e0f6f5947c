"""DAgger from live corrections, as the paper collected its data: drive, keep the corrections,
merge them into the dataset, retrain, drive again.

Iteration k has a dataset and a model, both kept and named:

- dataset `<name>-it<k>`: a manifest (results/dagger-<name>/dataset-it<k>.json) of run files.
  it0 is the workspace's recorded runs (runs/ without the closed-loop folders); it<k+1> adds
  the drives of model k that the safety driver had to correct.
- model `<name>-it<k>` in models/: trained on dataset k (it0 may instead be a model given).

Each model drives the same routes (`multinet.closed_loop`); its drives are written under
runs/dagger/<name>/it<k>/, where the viewer replays them. A drive run is added whole: its
frames are labelled autonomous or correctional, and the trainer's MomentConfig uses expert and
correctional frames only (the default `operation_modes`), so of a drive exactly its correction
segments become training moments: what the person did where the network went wrong.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from multinet.checkpoints import ModelInfo, list_models, write_atomic
from multinet.closed_loop import (
    DriveConfig,
    Driver,
    DriveResult,
    data_runs,
    drive_models,
    model_policy,
    realtime_factor,
    summarize,
)
from multinet.links import LinkError, open_lock, refuse_link, stays_inside
from multinet.moments import MomentConfig, index_run
from multinet.train import TrainConfig, train

OnEvent = Callable[[dict], None]
SESSION_MARK = ".session.json"  # in results/dagger-<name>/: {"state": "running" | "done"}
SESSION_LOCK = ".session.lock"  # held (flock) while a session runs; a kill releases it


class DaggerError(ValueError):
    """A DAgger request that cannot run as given; the message names the value and the fix."""


@dataclass(frozen=True)
class DaggerConfig:
    """A DAgger session: how many iterations, how models drive, how they are trained.

    `training` is a template: its runs, name and models_dir are set per iteration.
    """

    name: str = "dagger"
    iterations: int = 2
    drive: DriveConfig = field(default_factory=DriveConfig)
    training: TrainConfig = field(default_factory=lambda: TrainConfig(save=False))
    start_model: str | None = None  # a model in models/ to be iteration 0; None: train it
    device: str = "cpu"  # where the driving network runs

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if not self.name or any(c in self.name for c in "/\\ ") or self.name.startswith("."):
            raise ValueError(f"name {self.name!r} must be a plain file name (no /, spaces)")


@dataclass
class Iteration:
    """One DAgger iteration: its dataset, its model and how autonomously that model drove."""

    index: int
    model: str
    dataset: str  # the manifest, relative to the workspace
    runs: int  # run files in the dataset
    added_runs: list[str]  # drives of the previous model merged in (relative paths)
    added_moments: int  # training moments those drives gave (their corrections)
    autonomy: float | None  # pooled over all modes and routes, percent
    summary: list[dict]  # closed_loop.summarize of this model's drives
    drives: str  # the folder of its drives, relative to the workspace
    realtime_factor: float


def _rel(path: Path, root: Path) -> str:
    return str(Path(path).resolve().relative_to(root.resolve()))


def correction_moments(path: Path, moments: MomentConfig) -> int:
    """How many training moments a drive gives under the trainer's moment settings."""
    return int(len(index_run(Path(path), moments, "all").frames))


def fine_tune_sources(models_dir: Path, name: str, kind: str,
                      mode_names: Sequence[str]) -> tuple[str, ...]:
    """The checkpoint files a fine-tuning of model `name` starts from, one per network the
    trainer builds (`TrainConfig.init_from`): DAgger retrains the model that drove, as the
    paper did, rather than a fresh one. The kind and modes must be the model's own."""
    models = {m.name: m for m in list_models(Path(models_dir))}
    info = models.get(name)
    if info is None or info.error:
        raise DaggerError(f"no usable model named {name!r} to fine-tune in {models_dir}; "
                          f"models: {', '.join(sorted(models)) or 'none'}")
    if info.kind != kind or tuple(info.modes) != tuple(mode_names):
        raise DaggerError(f"model {name!r} is a {info.kind} net over {', '.join(info.modes)}; "
                          f"fine-tuning keeps both (asked: {kind} over {', '.join(mode_names)})")
    if kind != "mtl":
        return (str(info.paths[0]),)
    members = info.meta.get("members", {})
    missing = [m for m in mode_names if m not in members]
    if missing:
        raise DaggerError(f"MTL model {name!r} lacks the network of {', '.join(missing)}")
    return tuple(str(Path(models_dir) / members[m]) for m in mode_names)


def write_manifest(workspace: Path, config: DaggerConfig, k: int, runs: Sequence[Path],
                   added: Sequence[Path]) -> Path:
    """results/dagger-<name>/dataset-it<k>.json: the dataset of iteration k, atomically."""
    path = workspace / "results" / f"dagger-{config.name}" / f"dataset-it{k}.json"
    doc = {"name": f"{config.name}-it{k}", "iteration": k,
           "runs": [_rel(p, workspace) for p in runs], "added": [_rel(p, workspace) for p in added],
           "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    write_atomic(path, json.dumps(doc, indent=1).encode())
    return path


def read_manifest(workspace: Path, path: Path) -> list[Path]:
    """The run files a dataset manifest names (absolute)."""
    return [workspace / p for p in json.loads(Path(path).read_text())["runs"]]


def _find_model(workspace: Path, name: str) -> ModelInfo:
    models = {m.name: m for m in list_models(workspace / "models")}
    if name not in models:
        raise DaggerError(f"no model named {name!r} in {workspace / 'models'}; models: "
                          f"{', '.join(sorted(models)) or 'none'}")
    return models[name]


def train_iteration(workspace: Path, config: DaggerConfig, k: int, runs: Sequence[Path],
                    on_event: OnEvent | None) -> ModelInfo:
    """Train model `<name>-it<k>` on `runs` with the training template; returns it listed."""
    name = f"{config.name}-it{k}"
    cfg = replace(config.training, runs=tuple(str(p) for p in runs), name=name, save=True,
                  models_dir=str(workspace / "models"), resume=False, keep_state=False)

    def relay(event: dict) -> None:
        if on_event is not None:
            on_event({**event, "stage": "train", "iteration": k})

    train(cfg, relay)
    return _find_model(workspace, name)


def _pooled(results: Sequence[DriveResult]) -> float | None:
    elapsed = sum(r.elapsed_s for r in results)
    return (1 - sum(r.corrected_s for r in results) / elapsed) * 100 if elapsed else None


def check_names_free(workspace: Path, config: DaggerConfig) -> None:
    """Refuse to overwrite the models, drives or datasets of an earlier session of this name."""
    taken = [m.name for m in list_models(workspace / "models")
             if m.name.startswith(f"{config.name}-it")]
    drives = workspace / "runs" / "dagger" / config.name
    if taken or drives.exists():
        what = f"models {', '.join(taken)}" if taken else f"drives in {drives}"
        raise DaggerError(f"a DAgger session named {config.name!r} exists ({what}); pick another "
                          "--name or remove it")


def _session_folder(workspace: Path, config: DaggerConfig) -> Path:
    return workspace / "results" / f"dagger-{config.name}"


def _mark(folder: Path, state: str) -> None:
    refuse_link(folder / SESSION_MARK, "DAgger session mark")
    doc = {"state": state, "pid": os.getpid(), "at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    write_atomic(folder / SESSION_MARK, json.dumps(doc).encode())


def _was_killed(folder: Path) -> bool:
    """True when the session mark says running, read while we hold the lock: its writer died."""
    mark = folder / SESSION_MARK
    refuse_link(mark, "DAgger session mark")
    try:
        return json.loads(mark.read_text()).get("state") == "running"
    except (OSError, ValueError, AttributeError, RecursionError):
        return False


def clear_killed_session(workspace: Path, config: DaggerConfig) -> list[Path]:
    """Remove what a killed session of this name left: its models, drives and manifests.

    They are all its own: the session started only after check_names_free found none.
    """
    drives = workspace / "runs" / "dagger" / config.name
    remove_drives = drives.is_dir() and not drives.is_symlink()
    if remove_drives and not stays_inside(drives, workspace):  # a link above it leads out
        raise DaggerError(f"{drives} leads out of the workspace (a symbolic link); it is not "
                          "removed: remove the link, or pick another --name")
    prefix = f"{config.name}-it"
    gone = [p for m in list_models(workspace / "models") if m.name.startswith(prefix)
            for p in m.paths]
    gone += sorted((workspace / "models").glob(f"{prefix}*.state.pt"))
    for path in gone:
        path.unlink(missing_ok=True)
    if remove_drives:
        shutil.rmtree(drives)
        gone.append(drives)
    for manifest in _session_folder(workspace, config).glob("dataset-it*.json"):
        manifest.unlink()
        gone.append(manifest)
    return gone


@contextmanager
def dagger_session(workspace: Path, config: DaggerConfig) -> Iterator[list[Path]]:
    """Hold this session's name while it runs; yields what a killed earlier session left.

    A session of the same name still running is refused; one that was killed or failed (its
    mark says running, its lock is free) is cleared, so its name can be used again; a finished
    one is kept and its name refused (check_names_free).
    """
    folder = _session_folder(workspace, config)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        fd = open_lock(folder / SESSION_LOCK, "DAgger session lock")
    except LinkError as e:
        raise DaggerError(str(e)) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DaggerError(f"a DAgger session named {config.name!r} is running; wait for it "
                              "or pick another --name") from None
        try:
            cleared = clear_killed_session(workspace, config) if _was_killed(folder) else []
        except LinkError as e:
            raise DaggerError(str(e)) from None
        check_names_free(workspace, config)
        _mark(folder, "running")
        yield cleared
        _mark(folder, "done")
    finally:
        os.close(fd)


def run_dagger(workspace: Path, config: DaggerConfig,
               on_event: OnEvent | None = None) -> list[Iteration]:
    """Iterations 0..config.iterations: each model drives; its corrections grow the next dataset.

    Events (JSON-able dicts): {"type": "iteration", ...} when one is measured, the trainer's
    events with "stage": "train", closed_loop's "drive" events with "stage": "drive", and
    {"type": "cleared", "paths": [...]} first when a killed session of this name was cleared.
    """
    workspace = Path(workspace)
    start = _find_model(workspace, config.start_model) if config.start_model else None
    dataset = data_runs(workspace)  # the recorded runs: never the drives of a session
    if not dataset:
        raise DaggerError(f"no recorded runs in {workspace / 'runs'}; record or simulate some")
    with dagger_session(workspace, config) as cleared:
        if cleared and on_event is not None:
            on_event({"type": "cleared", "paths": [_rel(p, workspace) for p in cleared]})
        return _iterate(workspace, config, start, list(dataset), on_event)


def _iterate(workspace: Path, config: DaggerConfig, start: ModelInfo | None,
             dataset: list[Path], on_event: OnEvent | None) -> list[Iteration]:
    moments = config.training.moments
    added: list[Path] = []
    added_moments = 0
    iterations: list[Iteration] = []
    for k in range(config.iterations + 1):
        manifest = write_manifest(workspace, config, k, dataset, added)
        if k == 0 and start is not None:
            info = start
        else:
            info = train_iteration(workspace, config, k, dataset, on_event)
        drives = workspace / "runs" / "dagger" / config.name / f"it{k}"
        driver = Driver(info.name, info.kind, info.modes, model_policy(info, config.device))

        def relay(event: dict, k: int = k) -> None:
            if on_event is not None:
                on_event({**event, "stage": "drive", "iteration": k})

        results = drive_models([driver], config.drive, drives, relay)
        iteration = Iteration(
            index=k, model=info.name, dataset=_rel(manifest, workspace), runs=len(dataset),
            added_runs=[_rel(p, workspace) for p in added],
            added_moments=added_moments,
            autonomy=_pooled(results), summary=summarize(results, config.drive.confidence),
            drives=_rel(drives, workspace), realtime_factor=realtime_factor(results))
        iterations.append(iteration)
        if on_event is not None:
            on_event({"type": "iteration", **asdict(iteration)})
        gives = {Path(r.path): correction_moments(Path(r.path), moments) for r in results
                 if r.corrections > 0}
        added = [p for p, n in gives.items() if n > 0]  # a correction too short gives nothing
        added_moments = sum(gives.values())
        if k < config.iterations and not added:
            break  # nothing was corrected: no new data, the next model would be this one
        dataset = dataset + added
    return iterations


__all__ = [
    "clear_killed_session",
    "dagger_session",
    "DaggerConfig",
    "DaggerError",
    "Iteration",
    "correction_moments",
    "read_manifest",
    "run_dagger",
    "fine_tune_sources",
    "train_iteration",
    "write_manifest",
]
