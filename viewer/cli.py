"""`multinet-view`: one entry point, one module per subcommand under `viewer/commands/`.

Each command module defines HELP, `add_arguments(parser)` and `run(args) -> int`, and imports its
heavy dependencies inside `run`, so `--help` stays quick. Errors a user can fix (a missing file,
a bad value) end the process with exit code 2 and one line, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence

from viewer.command_table import COMMANDS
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


def joined_values(argv: Sequence[str]) -> list[str]:
    """`--steer-range -1,1` as `--steer-range=-1,1`: argparse takes a word that starts with '-'
    and is not a plain negative number for an option, so a negative range (LO,HI) would be
    refused as a missing argument; no option of ours is spelled like a number."""
    out: list[str] = []
    for word in argv:
        prev = out[-1] if out else ""
        if re.match(r"-\.?\d", word) and "," in word and prev.startswith("--") and "=" not in prev:
            out[-1] = f"{prev}={word}"
        else:
            out.append(word)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(joined_values(sys.argv[1:] if argv is None else argv))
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
