"""`multinet-view info PATH`: what a run holds, in a few lines."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from multinet.runs import Run
from viewer.commands import CommandError

HELP = "print frames, duration, time per behavioral mode, corrections and autonomy of runs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("paths", nargs="+", type=Path, metavar="PATH", help="run files (.h5) or folders")


def run(args: argparse.Namespace) -> int:
    from multinet.labels import LabelFormatError, effective_behavioral
    from multinet.runs import RunFormatError, list_runs
    from multinet.validate import validate

    files: list[Path] = []
    for path in args.paths:
        if not path.exists():
            raise CommandError(f"no such file or folder: {path}")
        files.extend(list_runs(path) if path.is_dir() else [path])
    if not files:
        raise CommandError(f"no run files (*.h5) in {', '.join(map(str, args.paths))}")
    for path in files:
        problems = validate(path)  # a broken file gets a sentence, never a traceback
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise CommandError(
                f"{path}: not a valid run: {problems[0]}{more}; "
                f"`multinet-view validate {path}` lists them"
            )
        try:
            with Run(path) as r:
                print(format_summary(path, r, effective_behavioral(r)))
        except (RunFormatError, LabelFormatError) as e:
            raise CommandError(str(e)) from None
    return 0


def format_summary(path: Path, run: Run, behavioral: np.ndarray) -> str:
    s = run.summary(behavioral)
    modes = ", ".join(f"{k} {v:.1f} s" for k, v in s.mode_seconds.items())
    corr = ", ".join(f"{c.start}-{c.stop - 1}" for c in s.corrections[:8])
    more = f" (+{len(s.corrections) - 8} more)" if len(s.corrections) > 8 else ""
    autonomy = "n/a (expert driving only)" if s.autonomy is None else f"{s.autonomy:.1f} %"
    return "\n".join(
        [
            f"{path}",
            f"  frames      {s.frames} ({run.width}x{run.height}, {run.encoding}, "
            f"{run.frame_rate:g} Hz)",
            f"  duration    {s.duration_s:.1f} s",
            f"  modes       {modes}",
            f"  corrections {len(s.corrections)}" + (f": frames {corr}{more}" if corr else ""),
            f"  autonomy    {autonomy}",
        ]
    )
