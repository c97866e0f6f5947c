"""Names that become paths: the one rule for every name a command turns into a file or folder.

`train --name`, `experiment --name`, `evaluate --drive --name`, `dagger --name` and
`import --name` become `models/<name>.safetensors`, `results/<name>/`, `runs/drives/<name>/`,
`runs/dagger/<name>/`, `runs/<name>.h5`. Such an option is declared with `type=FileName`, and
`check_file_names` checks every FileName of a parsed command line: the CLI calls it before a
command runs (exit 2, one line) and the job API before a job is queued (422), so both refuse
the same names for the same reason. The rule is the one request names follow (`NAME_RE`), with a
shorter limit: what commands add to a name (`-it12-furtive.safetensors`) keeps it a valid name.

This module imports nothing heavy: `multinet-view --help` stays quick.
"""

from __future__ import annotations

import argparse
import re

# A name a request may use: no separators, no leading dot, so never `..` nor a hidden file.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
FILE_NAME_MAX = 64  # + the longest suffix a command adds (~30) stays within NAME_RE's 128
SHOWN_MAX = 80  # characters of a refused name repeated in the message (never echo a megabyte)


class InvalidNameError(ValueError):
    """A name that cannot become a file or folder name in the workspace; the message says why."""


class FileName(str):
    """An argparse `type=` marking an option whose value becomes a file or folder name.

    Parsing only marks the value; `check_file_names` checks it, so the CLI can answer in one line
    (argparse's own type errors print the whole usage) and the API with a 422.
    """


class SanitizedFileName(FileName):
    """A FileName whose other characters the command maps to '_' itself, as documented.

    `import --name "pwm car"` writes `runs/pwm_car.h5` (multinet.importers.common.run_name):
    such a name is refused only for what makes it a path (a separator, `.`/`..`, a NUL, its
    length), not for a space.
    """


def name_problem(name: str, *, charset: bool = True) -> str | None:
    """Why `name` cannot be one file or folder name inside the workspace, or None when it can.

    `charset=False` leaves out the character-set rule (for SanitizedFileName).
    """
    if not name:
        return "is empty"
    if "\x00" in name:
        return "holds a NUL character"
    if name in (".", ".."):
        return "is not a name but a folder reference"
    if "/" in name or "\\" in name:
        return "must be one path component, without / or \\"
    if len(name) > FILE_NAME_MAX:
        return f"is {len(name)} characters long; at most {FILE_NAME_MAX}"
    if charset and not NAME_RE.match(name):
        return (
            "may hold only letters, digits, '_', '-' and '.', and must start with a letter or digit"
        )
    return None


def check_name(name: str, what: str = "name", *, charset: bool = True) -> str:
    """`name` itself when it may become a file or folder name, else InvalidNameError."""
    problem = name_problem(name, charset=charset)
    if problem is not None:
        shown = name if len(name) <= SHOWN_MAX else name[:SHOWN_MAX] + "..."
        raise InvalidNameError(f"{what} {shown!r} {problem}")
    return name


def check_file_names(args: argparse.Namespace) -> None:
    """Check every FileName value of a parsed command line; raise InvalidNameError on the first.

    Checked values are put back as plain `str`: a str subclass would travel on into what a
    command writes (a pickled resume state holds the name, and weights_only loading refuses
    any class it does not know).
    """
    for dest, value in sorted(vars(args).items()):
        values = value if isinstance(value, list) else [value]
        if not any(isinstance(v, FileName) for v in values):
            continue
        for v in values:
            if isinstance(v, FileName):
                charset = not isinstance(v, SanitizedFileName)
                check_name(v, f"--{dest.replace('_', '-')}", charset=charset)
        plain = [str(v) if isinstance(v, FileName) else v for v in values]
        setattr(args, dest, plain if isinstance(value, list) else plain[0])


__all__ = [
    "FILE_NAME_MAX",
    "FileName",
    "InvalidNameError",
    "NAME_RE",
    "SanitizedFileName",
    "check_file_names",
    "check_name",
    "name_problem",
]
