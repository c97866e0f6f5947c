"""`multinet-view export lerobot RUN... --out DIR`: runs as one LeRobot v3.0 dataset.

One episode per run: steer and motor as `observation.state` and `action`, both cameras as AV1
videos, the behavioral mode (with label edits) as the task, the operation mode as `intervention`
and `operation_mode`; see multinet/exporters/lerobot.py and docs/EXPORT.md. The folder appears
only when complete (written under a temporary name, then renamed); an existing, non-empty
folder is never written over.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from viewer.commands import CommandError

HELP = "export runs as a LeRobot dataset (codebase v3.0), one episode per run"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", metavar="RUN",
                   help="run files (.h5), or run names in the workspace's runs/")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="the dataset folder to create (new, or an empty folder)")
    p.add_argument("--workspace", type=Path, default=None, metavar="DIR",
                   help="the data folder, to find runs by name")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.exporters.lerobot import ExportError, export_lerobot
    from multinet.runs import RunFormatError
    from viewer.commands.export import _run_file
    from viewer.progress import report

    if args.workspace is not None and not args.workspace.is_dir():
        raise CommandError(f"no such workspace folder: {args.workspace}")
    files = [_run_file(r, args.workspace) for r in args.runs]
    if len(set(f.resolve() for f in files)) != len(files):
        raise CommandError("a run is named twice; each run is one episode")
    try:
        with tqdm(desc="export lerobot", unit="frame") as bar:
            def step(done: int, total: int) -> None:
                bar.total = total
                bar.update(done - bar.n)
                report(done / total, "encoding frames")

            result = export_lerobot(files, args.out, progress=step)
    except (ExportError, RunFormatError) as e:
        raise CommandError(str(e)) from None
    except OSError as e:
        raise CommandError(f"could not write {args.out}: {e.strerror or e}") from None
    print(f"{result.path}: LeRobot v3.0 dataset, {result.episodes} episode(s), "
          f"{result.frames} frames, {result.codec} video")
    for note in result.notes:
        print(f"  {note}")
    report(1.0, "exported", dataset=str(result.path), episodes=result.episodes,
           frames=result.frames)
    return 0
