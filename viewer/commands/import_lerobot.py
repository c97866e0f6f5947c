"""`multinet-view import lerobot DATASET... --out WORKSPACE`: LeRobot episodes -> runs.

A sub-source of `import` (viewer/commands/import_.py adds it with `add_parser`); the reading and
the translation are in multinet/importers/lerobot.py, the mapping table in docs/IMPORT.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from viewer.commands import CommandError

HELP = "LeRobot datasets (codebase v2.1 or v3.0), one run per episode"


def add_parser(sub: Any, common: Any, sources: Any, write_all: Any) -> None:
    """Add `lerobot` to import's sources. From import_.py: `common` adds the flags every source
    shares, `sources` checks the source paths, `write_all` writes checked plans (passed in, so
    neither module imports the other)."""
    p = sub.add_parser("lerobot", help=HELP,
                       description="Import LeRobot datasets (codebase v2.1 or v3.0, video or "
                                   "image features); one run per episode. Features not named "
                                   "are found by their names.")
    p.add_argument("datasets", nargs="+", type=Path, metavar="DATASET", help="dataset folders")
    p.add_argument("--list", action="store_true",
                   help="print the features, episodes and tasks, and the feature map, then stop")
    common(p, out_required=False)
    p.add_argument("--steer", metavar="FEATURE:NAME",
                   help="the steering element, e.g. action:angle or action:0 (default: an "
                        "element named steer, steering or angle; action first)")
    p.add_argument("--motor", metavar="FEATURE:NAME",
                   help="the motor element, e.g. action:throttle (default: motor or throttle)")
    p.add_argument("--left", metavar="FEATURE", help="the left (or only) camera feature")
    p.add_argument("--right", metavar="FEATURE", help="the right camera feature")
    p.add_argument("--mono", action="store_true",
                   help="ignore any right camera: the left image fills both sides")
    p.add_argument("--intervention", metavar="FEATURE",
                   help="the intervention flag (default: intervention or is_intervention)")
    p.add_argument("--steer-range", metavar="LO,HI",
                   help="raw steer LO -> 0 (full left), HI -> 1; default: the range info.json "
                        "states (multinet's export), else -1,1, checked: a value outside it "
                        "stops the import")
    p.add_argument("--motor-range", metavar="LO,HI",
                   help="raw motor LO -> 0, HI -> 1; default as --steer-range")
    p.add_argument("--episodes", metavar="LIST",
                   help="the episodes to import, e.g. 0,2-5 (default: all; episodes shorter "
                        "than a run, 2 frames, are skipped with a line)")
    p.add_argument("--mode-from", choices=("auto", "task", "none"), default="auto",
                   help="behavioral modes from each frame's task (task), never (none), or from "
                        "the task when every task names a mode (auto, the default)")
    p.add_argument("--behavioral-map", default="", metavar="TASK=MODE,...",
                   help="task texts -> direct, follow, furtive, e.g. 'Keep left=direct'")
    p.add_argument("--default-operation", default="expert",
                   choices=("expert", "autonomous", "correctional"),
                   help="operation mode where the dataset has no intervention (default expert)")
    p.set_defaults(_import=run_import, _sources=sources, _write_all=write_all)


def _features(args: argparse.Namespace) -> Any:
    from multinet.importers.lerobot import FeatureMap

    return FeatureMap(steer=args.steer, motor=args.motor, left=args.left, right=args.right,
                      intervention=args.intervention, mono=args.mono)


def _options(args: argparse.Namespace) -> Any:
    from multinet.importers.common import LinearMap, parse_index_list, parse_mode_map
    from multinet.importers.lerobot import LeRobotOptions
    from multinet.modes import BEHAVIORAL_NAMES, OPERATION_NAMES

    try:
        return LeRobotOptions(
            steer_range=LinearMap.parse(args.steer_range) if args.steer_range else None,
            motor_range=LinearMap.parse(args.motor_range) if args.motor_range else None,
            mode_from=args.mode_from, behavioral_map=parse_mode_map(args.behavioral_map),
            default_behavioral=BEHAVIORAL_NAMES.index(args.default_behavioral),
            default_operation=OPERATION_NAMES.index(args.default_operation),
            gap_factor=args.gap_factor, encoding=args.encoding,
            episodes=parse_index_list(args.episodes) if args.episodes else None,
        )
    except ValueError as e:  # a malformed range, map or episode list
        raise CommandError(str(e)) from None


def print_features(path: Path, given: Any, opts: Any) -> None:
    print("\n".join(feature_lines(path, given, opts)[0]))


def feature_lines(path: Path, given: Any, opts: Any) -> tuple[list[str], dict[str, str]]:
    """What `--list` shows: the dataset's features, episodes and tasks, and the map it would use
    with each signal's range (and where it came from) and the values the episodes hold; and the
    map itself (role -> feature), which the page shows to change."""
    from multinet.importers.common import SourceError, range_line
    from multinet.importers.lerobot import (
        chosen_episodes,
        ranges,
        read_dataset,
        resolve,
        signal_values,
    )

    ds = read_dataset(path)
    frames = sum(e.length for e in ds.episodes)
    lines = [f"{path}: LeRobot {ds.version}, {ds.fps:g} fps, robot {ds.robot_type or '-'}, "
             f"{len(ds.episodes)} episode(s), {frames} frames"]
    width = max(len(n) for n in ds.features)
    lines += [f"  {name:<{width}}  {f.describe()}" for name, f in ds.features.items()]
    lines.append("  tasks: " + "; ".join(f"{i}={t}" for i, t in sorted(ds.tasks.items())))
    try:
        roles = resolve(ds, given, opts.mode_from, opts.behavioral_map)
        described = roles.describe()
        lines.append("  map: " + ", ".join(f"{r}={v}" for r, v in described.items()))
        episodes, skipped = chosen_episodes(ds, opts.episodes)
        values = signal_values(ds, episodes, roles, {})
        for role, chosen in ranges(ds, roles, opts).items():
            v = values[role]
            line = range_line(role, str(getattr(roles, role)), chosen, v.min(), v.max())
            lines.append(f"    {line}")
        lines += [f"    {line}" for line in skipped]
    except SourceError as e:
        return [*lines, f"  map: incomplete: {e}"], {}
    return lines, {r: ("" if v == "-" else v) for r, v in described.items()}


def run_import(args: argparse.Namespace) -> int:
    from multinet.importers.lerobot import plan_lerobot

    args._sources(args, args.datasets)
    opts = _options(args)
    if args.list:
        for path in args.datasets:
            print_features(path, _features(args), opts)
        return 0
    if args.out is None:
        raise CommandError("--out WORKSPACE is needed to import (or use --list)")
    plans = [p for path in args.datasets
             for p in plan_lerobot(path, args.out / "runs", name=args.name,
                                   features=_features(args), options=opts)]
    return args._write_all(plans)
