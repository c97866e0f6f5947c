"""LeRobot datasets (codebase v2.1 and v3.0) -> runs, one run per episode.

The layout is in `multinet.lerobot_format`; reading the folder as untrusted data (paths that
must stay inside it, parquet through pyarrow, video through PyAV) is
multinet/importers/lerobot_dataset.py. This module is the translation.

The translation, documented in docs/IMPORT.md:
- steer and motor are elements of float features named in `info.json` (`action` first, then
  `observation.state`, then any other), found by their element names or chosen with
  `FEATURE:NAME` / `FEATURE:INDEX`; mapped linearly onto [0, 1] from the range the flag gives,
  else the one the feature's `info.range` states (multinet's export), else `0,1` for what
  multinet exported before it stated units, else `-1,1` (DonkeyCar's angle and throttle); an
  assumed range the data leaves is refused, naming the observed min/max and the flag;
- episodes shorter than a run (multinet.runs.MIN_RUN_FRAMES) are skipped with one line;
- the left camera is the video or image feature whose name says left, else the first; the right
  one the feature that says right (none: mono, the left frame fills both sides);
- the behavioral mode is the frame's task, by name or through a map (`mode_from`);
- the operation mode is `operation_mode` when present (multinet's own export), else
  `intervention`: 1 -> correctional, 0 -> autonomous (HG-DAgger: the policy drove); a dataset
  with neither is expert driving (teleoperated demonstrations);
- timestamps are the episode's `timestamp` column (seconds from the episode's start).

pyarrow and PyAV are the optional extra `import`; without them a SourceError says so.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from multinet import lerobot_format as fmt
from multinet.importers.common import (
    ChosenRange,
    LinearMap,
    ModeNames,
    SourceError,
    refuse_outside,
    run_name,
    run_path,
)
from multinet.importers.lerobot_dataset import (
    Dataset,
    Episode,
    column,
    episode_rows,
    frames,
    read_dataset,
)
from multinet.importers.plan import PlannedRun, Progress
from multinet.ingest import IngestReport, ModeStream, SignalStream, ingest
from multinet.modes import OperationMode
from multinet.runs import Encoding, too_short

ModeFrom = Literal["auto", "task", "none"]
UNIT_RANGE, DONKEY_RANGE = LinearMap(0.0, 1.0), LinearMap(-1.0, 1.0)


@dataclass(frozen=True)
class Signal:
    """An element of a feature: `action:steer` is feature `action`, element `steer`."""

    feature: str
    element: int
    name: str  # the element's name, or its index as text

    def __str__(self) -> str:
        return f"{self.feature}:{self.name}"


@dataclass(frozen=True)
class FeatureMap:
    """Which features play which role; None means: find it by name (see `resolve`)."""

    steer: str | None = None  # FEATURE:NAME, FEATURE:INDEX or a scalar FEATURE
    motor: str | None = None
    left: str | None = None
    right: str | None = None
    intervention: str | None = None
    mono: bool = False


@dataclass(frozen=True)
class Roles:
    steer: Signal
    motor: Signal
    left: str
    right: str | None
    operation: str | None  # the operation_mode or intervention column
    behavioral: ModeFrom

    def describe(self) -> dict[str, str]:
        return {"steer": str(self.steer), "motor": str(self.motor), "left": self.left,
                "right": self.right or "-", "operation": self.operation or "-",
                "behavioral": "task" if self.behavioral == "task" else "-"}


@dataclass(frozen=True)
class LeRobotOptions:
    """How a dataset's values become a run's; the CLI flags of `import lerobot` map to these."""

    steer_range: LinearMap | None = None  # None: as info.json states, else assumed (`ranges`)
    motor_range: LinearMap | None = None
    episodes: frozenset[int] | None = None  # None: every episode
    mode_from: ModeFrom = "auto"  # auto: the task when every task names a mode
    behavioral_map: Mapping[str, str] = field(default_factory=dict)  # task text -> mode
    default_behavioral: int = 0
    default_operation: int = 0  # where the dataset has no intervention column
    gap_factor: float = 2.0
    size: tuple[int, int] = (94, 168)
    encoding: Encoding = "jpeg"

    def __post_init__(self) -> None:
        ModeNames.behavioral(self.behavioral_map)  # raises ValueError naming a bad map item


# --- roles ---------------------------------------------------------------------------------------

def _signal(ds: Dataset, text: str, role: str) -> Signal:
    feature, sep, element = text.rpartition(":")
    if not sep:
        feature, element = text, ""
    f = ds.features.get(feature)
    if f is None or f.is_camera or f.dtype not in ("float32", "float64", "int64", "int32"):
        numeric = [n for n, g in ds.features.items() if not g.is_camera]
        raise SourceError(f"{ds.path / fmt.INFO}: --{role} {text!r}: no numeric feature "
                          f"{feature!r} (features: {', '.join(numeric)})")
    if not element:
        if f.size != 1:
            raise SourceError(f"--{role} {text!r}: {feature} has {f.size} elements; choose one "
                              f"as {feature}:NAME or {feature}:INDEX")
        return Signal(feature, 0, "0")
    if f.names and element in f.names:
        return Signal(feature, f.names.index(element), element)
    if element.isdigit() and int(element) < f.size:
        name = f.names[int(element)] if f.names and int(element) < len(f.names) else element
        return Signal(feature, int(element), name)
    raise SourceError(f"--{role} {text!r}: {feature} has no element {element!r} "
                      f"(elements: {', '.join(f.names or map(str, range(f.size)))})")


def _find_signal(ds: Dataset, words: tuple[str, ...]) -> Signal | None:
    order = [fmt.ACTION, fmt.STATE] + sorted(n for n in ds.features
                                             if n not in (fmt.ACTION, fmt.STATE))
    for name in order:
        f = ds.features.get(name)
        if f is None or f.is_camera or not f.dtype.startswith("float"):
            continue
        if f.size == 1 and (name.lower() in words or re.split(r"[./]", name)[-1].lower() in words):
            return Signal(name, 0, "0")
        for k, element in enumerate(f.names or ()):
            if element.lower() in words:
                return Signal(name, k, element)
    return None


def _camera(ds: Dataset, given: str | None, word: str, role: str) -> str | None:
    cams = ds.cameras()
    if given is not None:
        if given not in cams:
            raise SourceError(f"{ds.path / fmt.INFO}: --{role} {given!r} is not a camera "
                              f"feature (cameras: {', '.join(cams)})")
        return given
    named = [c for c in cams if word in c.lower()]
    return named[0] if named else None


def resolve(ds: Dataset, given: FeatureMap, mode_from: ModeFrom = "auto",
            behavioral_map: Mapping[str, str] | None = None) -> Roles:
    """The features that play each role, named or found by name; SourceError when one is missing."""
    signals = {}
    for role, words in (("steer", fmt.STEER_WORDS), ("motor", fmt.MOTOR_WORDS)):
        text = getattr(given, role)
        found = _signal(ds, text, role) if text else _find_signal(ds, words)
        if found is None:
            listed = "; ".join(f"{n} {f.describe()}" for n, f in ds.features.items()
                               if not f.is_camera)
            raise SourceError(f"{ds.path / fmt.INFO}: no feature element named "
                              f"{' or '.join(words[:3])}; choose one with --{role} FEATURE:NAME "
                              f"(features: {listed})")
        signals[role] = found
    left = _camera(ds, given.left, "left", "left") or ds.cameras()[0]
    right = None if given.mono else _camera(ds, given.right, "right", "right")
    if right == left:
        right = None
    if given.intervention is not None:
        if given.intervention not in ds.features:
            raise SourceError(f"{ds.path / fmt.INFO}: --intervention {given.intervention!r} is "
                              "not a feature")
        operation = given.intervention
    else:
        names = (fmt.OPERATION_MODE, *fmt.INTERVENTION_NAMES)
        operation = next((n for n in names if n in ds.features), None)
    return Roles(signals["steer"], signals["motor"], left, right, operation,
                 _mode_from(ds, mode_from, behavioral_map or {}))


def _mode_from(ds: Dataset, mode_from: ModeFrom, mapping: Mapping[str, str]) -> ModeFrom:
    if mode_from != "auto":
        return mode_from
    names = ModeNames.behavioral(mapping)
    return "task" if ds.tasks and all(names.index(t) is not None for t in ds.tasks.values()) \
        else "none"


# --- planning ------------------------------------------------------------------------------------

def chosen_range(ds: Dataset, signal: Signal, given: LinearMap | None, role: str) -> ChosenRange:
    """The flag's range, else the one info.json states for the element, else an assumption."""
    if given is not None:
        return ChosenRange(given, f"--{role}-range", assumed=False)
    stated = ds.features[signal.feature].ranges.get(signal.name)
    if stated is not None:
        return ChosenRange(LinearMap(*stated), f"{fmt.INFO} {signal.feature} info.range",
                           assumed=False)
    if ds.robot_type == fmt.LEGACY_ROBOT_TYPE and signal.name in fmt.CONTROL_NAMES:
        return ChosenRange(UNIT_RANGE, f"robot_type {fmt.LEGACY_ROBOT_TYPE} without units: "
                           "multinet's [0, 1]", assumed=True)
    return ChosenRange(DONKEY_RANGE, "assumed: DonkeyCar's and ROS's units", assumed=True)


def ranges(ds: Dataset, roles: Roles, opts: LeRobotOptions) -> dict[str, ChosenRange]:
    """steer and motor -> the range each is read with (`chosen_range`)."""
    return {"steer": chosen_range(ds, roles.steer, opts.steer_range, "steer"),
            "motor": chosen_range(ds, roles.motor, opts.motor_range, "motor")}


def signal_values(ds: Dataset, episodes: list[Episode], roles: Roles,
                  files: dict[Path, Any]) -> dict[str, np.ndarray]:
    """steer and motor -> their raw values over `episodes` (for the range check and --list)."""
    out: dict[str, list[np.ndarray]] = {"steer": [], "motor": []}
    for ep in episodes:
        table = episode_rows(ds, ep, [roles.steer.feature, roles.motor.feature], files)
        for role, sig in (("steer", roles.steer), ("motor", roles.motor)):
            where = f"{ds.path}: episode {ep.index}"
            out[role].append(column(table, sig.feature, ds.features[sig.feature].size,
                                    where)[:, sig.element])
    return {role: np.concatenate(v) if v else np.zeros(0) for role, v in out.items()}


def chosen_episodes(ds: Dataset, wanted: frozenset[int] | None) -> tuple[list[Episode],
                                                                          list[str]]:
    """(the episodes to import, one note per episode skipped as shorter than a run)."""
    if wanted is not None:
        have = {ep.index for ep in ds.episodes}
        missing = sorted(wanted - have)
        if missing:
            raise SourceError(f"{ds.path}: --episodes {missing[0]}: no such episode (episodes "
                              f"{_spans(sorted(have))})")
    keep, notes = [], []
    for ep in ds.episodes:
        if wanted is not None and ep.index not in wanted:
            continue
        short = too_short(ep.length)
        if short:
            notes.append(f"episode {ep.index} skipped: {short}")
            continue
        keep.append(ep)
    if not keep:
        raise SourceError(f"{ds.path}: no episode to import"
                          + (f" ({'; '.join(notes)})" if notes else ""))
    return keep, notes


def _spans(values: list[int]) -> str:
    """[0, 1, 2, 5] -> '0-2, 5'."""
    out: list[str] = []
    for v in values:
        if out and out[-1].split("-")[-1] == str(v - 1):
            out[-1] = f"{out[-1].split('-')[0]}-{v}"
        else:
            out.append(str(v))
    return ", ".join(out)


def _operation(table: Any, name: str | None, opts: LeRobotOptions, where: str) -> np.ndarray:
    """operation_mode as it is; an intervention flag 1 -> correctional, 0 -> autonomous."""
    n = table.num_rows
    if name is None:
        return np.full(n, opts.default_operation, np.int64)
    raw = column(table, name, 1, where)[:, 0]
    if name == fmt.OPERATION_MODE:
        bad = ~np.isin(raw, [0, 1, 2])
        if bad.any():
            raise SourceError(f"{where}: {name} {raw[bad][0]:g} is not an operation mode "
                              "index (0 expert, 1 autonomous, 2 correctional)")
        return raw.astype(np.int64)
    return np.where(raw > 0.5, int(OperationMode.CORRECTIONAL), int(OperationMode.AUTONOMOUS))


def _behavioral(ds: Dataset, table: Any, roles: Roles, opts: LeRobotOptions,
                where: str) -> np.ndarray | None:
    if roles.behavioral != "task":
        return None
    names = ModeNames.behavioral(opts.behavioral_map)
    out = []
    for k, index in enumerate(table["task_index"].to_pylist()):
        task = ds.tasks.get(index)
        if task is None:
            raise SourceError(f"{where}: row {k}: task_index {index} is not in the task list")
        mode = names.index(task)
        if mode is None:
            raise names.unknown(task, f"{where}: task", "--behavioral-map")
        out.append(mode)
    return np.asarray(out, np.int64)


def _plan_episode(ds: Dataset, ep: Episode, roles: Roles, path: Path,
                  opts: LeRobotOptions, files: dict[Path, Any],
                  chosen: dict[str, ChosenRange]) -> PlannedRun:
    where = f"{ds.path}: episode {ep.index}"
    cams = [roles.left] + ([roles.right] if roles.right else [])
    columns = [roles.steer.feature, roles.motor.feature] + \
        [c for c in cams if ds.features[c].dtype == "image"] + \
        ([roles.operation] if roles.operation else [])
    table = episode_rows(ds, ep, columns, files)
    times = column(table, "timestamp", 1, where)[:, 0]
    notes: list[str] = []
    controls = {}
    for role, sig in (("steer", roles.steer), ("motor", roles.motor)):
        raw = column(table, sig.feature, ds.features[sig.feature].size, where)[:, sig.element]
        lin = chosen[role].map
        controls[role], clipped = lin.apply(raw)
        notes += [f"{role}: {clipped} value(s) of {sig} outside {lin} clipped"] if clipped else []
    operation = _operation(table, roles.operation, opts, where)
    behavioral = _behavioral(ds, table, roles, opts, where)
    left, left_video = frames(ds, ep, table, roles.left, times, where)
    right, right_video = frames(ds, ep, table, roles.right, times, where) if roles.right \
        else (None, None)
    attrs: dict[str, Any] = {"import": {
        "importer": "lerobot", "codebase_version": ds.version, "dataset": ds.path.name,
        "episode": ep.index, "robot_type": ds.robot_type, "fps": ds.fps,
        "roles": roles.describe(),
        "steer_range": str(chosen["steer"]), "motor_range": str(chosen["motor"]),
        "behavioral_map": dict(opts.behavioral_map),
    }}
    if ds.robot_type:
        attrs["car"] = ds.robot_type
    if right is None:
        attrs["stereo_from_mono"] = "one camera: its frame fills both sides (zero disparity)"

    def write(progress: Progress | None) -> IngestReport:
        try:
            return ingest(
                path, left=left, right=right, steer=SignalStream(times, controls["steer"]),
                motor=SignalStream(times, controls["motor"]),
                operation=ModeStream(times, operation),
                behavioral=None if behavioral is None else ModeStream(times, behavioral),
                default_behavioral=opts.default_behavioral, size=opts.size,
                gap_factor=opts.gap_factor,
                source=f"lerobot {ds.version}: {ds.path.name} episode {ep.index}",
                attrs=attrs, progress=progress, encoding=opts.encoding,
            )
        finally:
            for video in (left_video, right_video):
                if video is not None:
                    video.close()

    return PlannedRun(path, f"{ds.path} ({ds.version}, episode {ep.index})", ep.length, write,
                      notes)


def plan_lerobot(dataset: str | Path, runs_dir: str | Path, *, name: str | None = None,
                 features: FeatureMap | None = None,
                 options: LeRobotOptions | None = None) -> list[PlannedRun]:
    """Read and check a dataset; one planned run per episode, `<name>` or `<name>_episodeK`.

    Raises SourceError for a damaged dataset and RunExistsError when a run name is taken;
    nothing is written until a plan's `write` is called.
    """
    try:
        import av  # noqa: F401 - checked here, so a missing extra is one line, not a frame error
        import pyarrow as pa
    except ImportError as e:
        raise SourceError(f"importing LeRobot datasets needs {e.name}: pip install "
                          "'multinet-view[import]'") from None
    opts = options or LeRobotOptions()
    try:
        ds = read_dataset(dataset)
        roles = resolve(ds, features or FeatureMap(), opts.mode_from, opts.behavioral_map)
        base = run_name(name or ds.path.resolve().name)
        episodes, skipped = chosen_episodes(ds, opts.episodes)
        files: dict[Path, Any] = {}  # data files read, shared by the episodes they hold
        chosen = ranges(ds, roles, opts)
        values = signal_values(ds, episodes, roles, {})  # two columns; the plans read more
        for role, sig in (("steer", roles.steer), ("motor", roles.motor)):
            refuse_outside(values[role], chosen[role], f"{ds.path}: {role} {sig}",
                           f"--{role}-range")
        plans = []
        for ep in episodes:
            stem = base if len(ds.episodes) == 1 else f"{base}_episode{ep.index}"
            plans.append(_plan_episode(ds, ep, roles, run_path(Path(runs_dir), stem), opts,
                                       files, chosen))
        signals = (("steer", roles.steer), ("motor", roles.motor))
        plans[0].notes[:0] = skipped + [f"{role}: {sig} read as {chosen[role]}"
                                        for role, sig in signals]
    except SourceError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, AttributeError, RecursionError,
            pa.ArrowException) as e:
        # each known hostile form has its own message; this says the same for any other
        raise SourceError(f"{dataset}: not a LeRobot dataset this importer can read "
                          f"({type(e).__name__}: {str(e)[:200]})") from None
    if roles.behavioral == "none" and opts.mode_from == "auto" and ds.tasks:
        plans[0].notes.append("tasks do not name behavioral modes; every frame is the default "
                              "(map them with --mode-from task --behavioral-map TASK=MODE)")
    return plans


__all__ = [
    "Dataset", "Episode", "FeatureMap", "LeRobotOptions", "Roles", "Signal", "chosen_episodes",
    "chosen_range", "plan_lerobot", "ranges", "read_dataset", "resolve", "signal_values",
]
