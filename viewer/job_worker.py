"""The child process of a server job: runs one `multinet-view` command, reporting its progress.

`python -m viewer.job_worker --events FILE -- COMMAND ARGS...` sets `MULTINET_VIEW_EVENTS`, makes
every tqdm bar report to it (the outermost bar sets the progress, an inner bar refines it), and
runs the command as the CLI would. Output goes to the job's log; the exit code is the command's.
It dies with the server that started it, its whole process group with it (viewer.parent_death).
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from typing import Any

from viewer.parent_death import die_with_parent
from viewer.progress import EVENTS_ENV, report, report_written

_open_bars: list[Any] = []  # tqdm bars, outermost first
_last_report = [0.0]
REPORT_EVERY_S = 0.25
SERVER_PID_ENV = "MULTINET_VIEW_SERVER_PID"  # the server that started this worker


def _fraction(bar: Any) -> float | None:
    total = getattr(bar, "total", None)
    if not total:
        return None
    return min(max(bar.n / total, 0.0), 1.0)


def _report_bars(force: bool = False) -> None:
    """Progress from the open bars: outer fraction, refined by the next bar inside it."""
    now = time.monotonic()
    if not force and now - _last_report[0] < REPORT_EVERY_S:
        return
    _last_report[0] = now
    bars = [b for b in _open_bars if _fraction(b) is not None]
    if not bars:
        return
    outer = bars[0]
    progress = _fraction(outer) or 0.0
    if len(bars) > 1 and outer.total:
        progress += (_fraction(bars[1]) or 0.0) / outer.total
    desc = " / ".join(f"{b.desc or 'step'} {b.n}/{b.total}".strip() for b in bars[:2])
    report(min(progress, 1.0), desc)


def _install_tqdm_hook() -> None:
    """Replace tqdm's class with one that reports, before the command imports it.

    The bars are kept enabled (a job's stderr is not a terminal, so tqdm would switch itself off)
    but draw into nothing; each finished bar writes one summary line to the log instead.
    """
    import tqdm
    import tqdm.auto
    import tqdm.std

    base = tqdm.std.tqdm

    class ReportingTqdm(base):  # type: ignore[misc, valid-type]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            kwargs["disable"] = False
            kwargs["file"] = io.StringIO()
            kwargs.setdefault("mininterval", 0.1)
            super().__init__(*args, **kwargs)
            _open_bars.append(self)
            _report_bars(force=True)

        def update(self, n: float | None = 1) -> bool | None:
            out = super().update(n)
            _report_bars()
            return out

        def close(self) -> None:
            if self in _open_bars:
                _report_bars(force=True)
                _open_bars.remove(self)
                print(self.format_meter(**self.format_dict), file=sys.stderr, flush=True)
            super().close()

    for module in (tqdm, tqdm.std, tqdm.auto):
        module.tqdm = ReportingTqdm  # type: ignore[attr-defined, misc]
    try:
        import tqdm.autonotebook

        tqdm.autonotebook.tqdm = ReportingTqdm  # type: ignore[attr-defined, misc]
    except ImportError:
        pass


WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC
WRITE_EVENTS = ("os.rename", "shutil.copyfile", "shutil.copytree", "os.link")  # (src, dst, ...)


def _written_path(event: str, args: tuple[Any, ...]) -> Any:
    """The path an audit event writes to, or None when it writes nothing."""
    if event == "open" and len(args) >= 3:
        path, mode, flags = args[:3]
        writes = (isinstance(flags, int) and flags & WRITE_FLAGS) or (
            isinstance(mode, str) and any(c in mode for c in "wax+"))
        return path if writes else None
    if event in WRITE_EVENTS and len(args) >= 2:  # os.replace raises os.rename's event
        return args[1]
    return None


def record_writes() -> set[str]:
    """Every file this process opens for writing or renames or copies into place, absolute.

    An audit hook (PEP 578) sees the command's own writes and nothing else, so the server
    names in a job's result only the files this job made: another job writing beside it at
    the same time (an export beside a training) is never counted as this one's.
    """
    written: set[str] = set()

    def hook(event: str, args: tuple[Any, ...]) -> None:
        path = _written_path(event, args)
        if isinstance(path, (str, bytes, os.PathLike)):
            try:
                written.add(os.path.abspath(os.fsdecode(path)))
            except (TypeError, ValueError):
                pass

    sys.addaudithook(hook)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m viewer.job_worker")
    parser.add_argument("--events", required=True, help="JSON-lines file for progress events")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND ARGS...")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    os.environ[EVENTS_ENV] = args.events
    server = os.environ.pop(SERVER_PID_ENV, "")
    if server.isdigit():  # started by a server: die with it, whatever way it ends
        die_with_parent(int(server), group=True, pdeathsig=True)
    _install_tqdm_hook()
    from viewer.cli import main as cli_main

    print(f"$ multinet-view {' '.join(command)}", file=sys.stderr, flush=True)
    written = record_writes()
    code = cli_main(command)
    mine = sorted(p for p in written if os.path.isfile(p))
    report(1.0 if code == 0 else None, "done" if code == 0 else f"exit code {code}")
    report_written(mine)
    return code


if __name__ == "__main__":
    sys.exit(main())
