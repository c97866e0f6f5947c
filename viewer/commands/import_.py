"""`multinet-view import donkeycar|rosbag|lerobot SOURCE... --out WORKSPACE`: sources -> runs.

Every source is read and checked before any run is written, so a damaged third tub stops the
import before the first two are written; each run is then written atomically (see
multinet.ingest), checked with validate, and reported with what was left out.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from viewer.commands import CommandError
from viewer.names import SanitizedFileName

HELP = "import DonkeyCar tubs, ROS bags or LeRobot datasets into a workspace as runs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="source", metavar="SOURCE", required=True)
    dk = sub.add_parser("donkeycar", help="DonkeyCar tubs (v2 or v1), one run per session",
                        description="Import DonkeyCar tubs (v2 or v1); one run per session.")
    dk.add_argument("tubs", nargs="+", type=Path, metavar="TUB", help="tub folders")
    _common(dk)
    dk.add_argument("--image-key", default="cam/image_array",
                    help="the camera field of the tub (default cam/image_array)")
    dk.add_argument("--behavior-map", default="", metavar="LABEL=MODE,...",
                    help="behavior/label (or behavior/state) values -> direct, follow, furtive, "
                         "e.g. Left_Lane=direct,Right_Lane=follow")
    dk.set_defaults(_import=_import_donkeycar)

    rb = sub.add_parser("rosbag", help="ROS1 bags, ROS2 bags (sqlite3, mcap), bare .mcap files",
                        description="Import ROS1 bags, ROS2 bag folders (sqlite3 or mcap) or "
                                    "bare .mcap files (ros1 or ros2 profile); one run per bag. "
                                    "Topics not named are found by name, mode topics also by "
                                    "their content (docs/IMPORT.md).")
    rb.add_argument("bags", nargs="+", type=Path, metavar="BAG",
                    help=".bag files, ROS2 folders or .mcap files")
    rb.add_argument("--list", action="store_true",
                    help="print the topics with types and counts, and the topic map, then stop")
    _common(rb, out_required=False)
    for role, what in (("left", "left (or only) camera image"), ("right", "right camera image"),
                       ("steer", "steering"), ("motor", "motor / throttle"),
                       ("behavioral", "behavioral mode"), ("operation", "operation mode")):
        rb.add_argument(f"--{role}", metavar="TOPIC", help=f"topic of the {what}")
    rb.add_argument("--mono", action="store_true",
                    help="ignore any right camera: the left image fills both sides")
    rb.add_argument("--steer-range", default=None, metavar="LO,HI",
                    help="raw steer LO -> 0 (full left), HI -> 1 (full right); default -1,1, "
                         "checked: a value outside it stops the import; use 1,-1 where "
                         "positive turns left (REP 103)")
    rb.add_argument("--motor-range", default=None, metavar="LO,HI",
                    help="raw motor LO -> 0 (full reverse), HI -> 1; default -1,1, checked")
    rb.add_argument("--time", choices=("header", "bag"), default="header",
                    help="header stamps where messages carry them (default), or bag times")
    rb.add_argument("--behavioral-map", default="", metavar="VALUE=MODE,...",
                    help="recorded behavioral values -> direct, follow, furtive")
    rb.add_argument("--operation-map", default="", metavar="VALUE=MODE,...",
                    help="recorded operation values -> expert, autonomous, correctional")
    rb.add_argument("--default-operation", default="expert",
                    choices=("expert", "autonomous", "correctional"),
                    help="operation mode where the bag has none (default expert)")
    rb.set_defaults(_import=_import_rosbag)

    from viewer.commands import import_lerobot

    import_lerobot.add_parser(sub, _common, _sources, _write_all)


def _common(p: argparse.ArgumentParser, out_required: bool = True) -> None:
    p.add_argument("--out", type=Path, required=out_required, metavar="WORKSPACE",
                   help="the workspace; runs are written to WORKSPACE/runs/")
    p.add_argument("--name", type=SanitizedFileName,
                   help="the run name (one source only; default: the source's name)")
    p.add_argument("--default-behavioral", default="direct",
                   choices=("direct", "follow", "furtive"),
                   help="behavioral mode where the source has none (default direct)")
    p.add_argument("--gap-factor", type=float, default=2.0,
                   help="a pause longer than this many frame periods is a gap (default 2)")
    p.add_argument("--encoding", choices=("jpeg", "raw"), default="jpeg",
                   help="how the run stores frames (default jpeg)")


def run(args: argparse.Namespace) -> int:
    from multinet.importers.common import RunExistsError, SourceError
    from multinet.ingest import IngestError

    try:
        return int(args._import(args))
    except (SourceError, IngestError, RunExistsError) as e:
        raise CommandError(str(e)) from None


def _sources(args: argparse.Namespace, paths: list[Path]) -> None:
    if args.name and len(paths) > 1:
        raise CommandError(f"--name names one run, but {len(paths)} sources were given")
    for p in paths:
        if not p.exists():
            raise CommandError(f"no such file or folder: {p}")


def _import_donkeycar(args: argparse.Namespace) -> int:
    from multinet.importers.common import parse_mode_map
    from multinet.importers.donkeycar import DonkeyOptions, plan_donkeycar
    from multinet.modes import BEHAVIORAL_NAMES

    _sources(args, args.tubs)
    try:
        opts = DonkeyOptions(
            image_key=args.image_key, behavior_map=parse_mode_map(args.behavior_map),
            default_behavioral=BEHAVIORAL_NAMES.index(args.default_behavioral),
            gap_factor=args.gap_factor, encoding=args.encoding,
        )
    except ValueError as e:  # a malformed map
        raise CommandError(str(e)) from None
    plans = [p for tub in args.tubs
             for p in plan_donkeycar(tub, args.out / "runs", name=args.name, options=opts)]
    return _write_all(plans)


def _import_rosbag(args: argparse.Namespace) -> int:
    from multinet.importers.common import LinearMap, parse_mode_map
    from multinet.importers.rosbag import RosbagOptions, TopicMap, plan_rosbag
    from multinet.modes import BEHAVIORAL_NAMES, OPERATION_NAMES

    _sources(args, args.bags)
    topics = TopicMap(left=args.left, right=args.right, steer=args.steer, motor=args.motor,
                      behavioral=args.behavioral, operation=args.operation, mono=args.mono)
    try:
        opts = RosbagOptions(
            steer_range=LinearMap.parse(args.steer_range) if args.steer_range else None,
            motor_range=LinearMap.parse(args.motor_range) if args.motor_range else None,
            time_source=args.time,
            behavioral_map=parse_mode_map(args.behavioral_map),
            operation_map=parse_mode_map(args.operation_map),
            default_behavioral=BEHAVIORAL_NAMES.index(args.default_behavioral),
            default_operation=OPERATION_NAMES.index(args.default_operation),
            gap_factor=args.gap_factor, encoding=args.encoding,
        )
    except ValueError as e:  # a malformed range or map
        raise CommandError(str(e)) from None
    if args.list:
        for bag in args.bags:
            _print_topics(bag, topics, opts)
        return 0
    if args.out is None:
        raise CommandError("--out WORKSPACE is needed to import (or use --list)")
    plans = [plan_rosbag(bag, args.out / "runs", name=args.name, topics=topics, options=opts)
             for bag in args.bags]
    return _write_all(plans)


def _print_topics(bag: Path, given: Any, opts: Any) -> None:
    print("\n".join(topic_lines(bag, given, opts)[0]))


def topic_lines(bag: Path, given: Any, opts: Any) -> tuple[list[str], dict[str, str]]:
    """What `--list` shows of a bag (topics with types and counts, the topic map, each signal's
    range and values, how each mode topic was found), and the map itself: also the page's."""
    from multinet.importers.common import SourceError, range_line
    from multinet.importers.rosbag import list_topics, signal_spans, suggest_topics

    try:
        topics, roles, why = suggest_topics(bag, given, opts)
        problem = None
    except SourceError as e:
        topics, roles, why, problem = list_topics(bag), {}, {}, e
    width = max([len(t.name) for t in topics] + [5])
    twidth = max([len(t.msgtype) for t in topics] + [4])
    lines = [f"{bag}", f"  {'TOPIC':<{width}}  {'TYPE':<{twidth}}  COUNT"]
    lines += [f"  {t.name:<{width}}  {t.msgtype:<{twidth}}  {t.count}" for t in topics]
    if problem is not None:
        return [*lines, f"  map: incomplete: {problem}"], {}
    lines.append("  map: " + ", ".join(f"{r}={t or '-'}" for r, t in roles.items()))
    try:
        for role, (chosen, lo, hi) in signal_spans(bag, roles, opts).items():
            lines.append(f"    {range_line(role, roles[role], chosen, lo, hi)}")
    except SourceError as e:
        lines.append(f"    ranges: {e}")
    for role, reason in why.items():
        if role in ("behavioral", "operation") and roles.get(role):
            lines.append(f"    {role}: {roles[role]} found {reason}")
    return lines, {r: t or "" for r, t in roles.items()}


def _write_all(plans: list[Any]) -> int:
    from tqdm import tqdm

    from multinet.validate import validate

    seen: dict[Path, str] = {}
    for p in plans:
        if p.path in seen:
            raise CommandError(f"{seen[p.path]} and {p.source} would both be {p.path.name}; "
                               "import them one at a time with --name")
        seen[p.path] = p.source
    for p in plans:
        with tqdm(total=p.frames, desc=p.path.stem, unit="frame", leave=False) as bar:
            report = p.write(lambda done, total: bar.update(done - bar.n))
        problems = validate(report.path)
        if problems:  # our own fresh file: it must not stay looking like a run
            report.path.unlink()
            raise CommandError(f"{report.path}: the imported run is not valid: {problems[0]}")
        print(f"{report.path}: {report.frames} frames from {p.source}, "
              f"{len(report.gaps)} gap(s), {report.dropped} dropped")
        for note in p.notes + report.notes:
            print(f"  {note}")
    return 0
