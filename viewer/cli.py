"""`multinet-view`: one entry point, one module per subcommand under `viewer/commands/`.

Each command module defines HELP, `add_arguments(parser)` and `run(args) -> int`, and imports its
heavy dependencies inside `run`, so `--help` stays quick. Errors a user can fix (a missing file,
a bad value) end the process with exit code 2 and one line, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from viewer.command_table import COMMANDS, EXPORT_FORMATS
from viewer.commands import CommandError
from viewer.names import InvalidNameError, check_file_names


def _available() -> dict[str, object]:
    """Command modules that exist in this checkout (later issues add the rest)."""
    found = {}
    for name, module in COMMANDS.items():
        try:
            found[name] = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise
    return found


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="multinet-view",
        description="A workbench for MultiNet: runs, modes, training, evaluation, in the browser.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module in _available().items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)  # type: ignore[attr-defined]
        module.add_arguments(p)  # type: ignore[attr-defined]
        p.set_defaults(_run=module.run)  # type: ignore[attr-defined]
    return parser


def _format_parser(command: str, name: str) -> argparse.ArgumentParser:
    """The parser of `export FORMAT` (EXPORT_FORMATS), a command module of its own."""
    module = importlib.import_module(EXPORT_FORMATS[name])
    p = argparse.ArgumentParser(prog=f"multinet-view {command} {name}",
                                description=module.HELP)  # type: ignore[attr-defined]
    module.add_arguments(p)  # type: ignore[attr-defined]
    p.set_defaults(_run=module.run, command=f"{command} {name}")  # type: ignore[attr-defined]
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["export"] and argv[1:2] and argv[1] in EXPORT_FORMATS:
        args = _format_parser("export", argv[1]).parse_args(argv[2:])
    else:
        args = build_parser().parse_args(argv)
    try:
        check_file_names(args)  # names that become paths: one rule, before anything runs
        return int(args._run(args) or 0)
    except (CommandError, InvalidNameError) as e:
        print(f"multinet-view {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"multinet-view {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
