"""`multinet-view curate RUN --keep A:B [--keep C:D ...] --out NAME`: a trimmed copy of a run.

Frames [A, B), [C, D), ... of RUN become a new run `NAME.h5` beside it, with its labels and
exclusions carried over re-based (`multinet.curate`); the original is untouched. For a
physical cut: to leave frames out of training without a new file, exclude them in the Labels
tab (or `POST /runs/{name}/labels/exclusions`).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from viewer.commands import CommandError
from viewer.commands.run_choice import run_file
from viewer.names import FileName

HELP = "write a trimmed copy of a run: only the frame ranges kept (labels carried over)"
KEEP_RE = re.compile(r"^(\d{1,10}):(\d{1,10})$")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="RUN",
                   help="a run file (.h5), or a run name in the workspace's runs/")
    p.add_argument("--keep", action="append", required=True, metavar="A:B",
                   help="frames [A, B) to keep (B excluded, as in Python); repeat for more "
                        "ranges, in frame order")
    p.add_argument("--out", type=FileName, required=True, metavar="NAME",
                   help="the new run's name: NAME.h5 is written beside RUN (never replaced)")
    p.add_argument("--workspace", type=Path, default=None, metavar="DIR",
                   help="the data folder to find a run name in")


def parse_keep(text: str) -> tuple[int, int]:
    """'A:B' -> (A, B), else CommandError naming the value."""
    match = KEEP_RE.match(text.strip())
    if match is None:
        raise CommandError(f"--keep {text[:40]!r}: give a frame range as A:B, e.g. --keep 0:300")
    return int(match.group(1)), int(match.group(2))


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.curate import CurateError, trim_run
    from multinet.labels import LabelFormatError
    from multinet.runs import RunFormatError

    keep = [parse_keep(k) for k in args.keep]
    if args.workspace is not None and not args.workspace.is_dir():
        raise CommandError(f"no such workspace folder: {args.workspace}")
    src = run_file(args.run, args.workspace)
    dest = src.parent / f"{args.out}.h5"
    bars: list[tqdm] = []  # made at the first frame: a refused cut prints only its one line

    def progress(done: int, total: int) -> None:
        if not bars:
            bars.append(tqdm(total=total, unit="frame", desc=f"curate {dest.name}", leave=False))
        bars[0].update(done - bars[0].n)

    try:
        trim_run(src, dest, keep, progress)
    except (CurateError, RunFormatError, LabelFormatError) as e:
        raise CommandError(str(e)) from None
    finally:
        for bar in bars:
            bar.close()
    print(f"{dest}: frames {', '.join(f'{a}:{b}' for a, b in keep)} of {src.name}")
    return 0
