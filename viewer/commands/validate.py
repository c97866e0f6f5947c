"""`multinet-view validate PATH...`: check run files; exit 0 when all are valid, else 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "check run files against the format (exit 2 and one line per problem)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("paths", nargs="+", type=Path, metavar="PATH", help="run files (.h5) or folders")


def run(args: argparse.Namespace) -> int:
    from multinet.runs import list_runs
    from multinet.validate import validate

    files: list[Path] = []
    for path in args.paths:
        files.extend(list_runs(path) if path.is_dir() else [path])
    if not files:
        print("no run files found", file=sys.stderr)
        return 2
    bad = 0
    for path in files:
        problems = validate(path)
        bad += bool(problems)
        for problem in problems:
            print(f"{path}: {problem}", file=sys.stderr)
        if not problems:
            print(f"{path}: ok")
    return 2 if bad else 0
