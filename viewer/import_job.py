"""An import as a server job: the page's params as `multinet-view import` arguments, checked.

`import` reads its source from outside the workspace, so the generic rule of viewer/job_args.py
(every path inside the workspace) cannot hold for it; this module is its own rule instead: the
source path must resolve under the user's home (viewer/import_sources.py), the runs go to the
workspace (`--out`, set here, never by the params), and every other param is one of the import
command's own options, refused by its own parser otherwise (422).
"""

from __future__ import annotations

from typing import Any

from viewer.import_sources import SOURCES, ImportSourceError, source_path
from viewer.workspace import Workspace

SERVER_SET = ("out", "list")  # the server decides where runs go; a job never only lists


def job_argv(params: dict[str, Any], workspace: Workspace) -> list[str]:
    """`SOURCE PATH --out WORKSPACE --flag=value ...` for {source, path, ...options}."""
    from viewer.job_args import JobParamsError, command_parser
    from viewer.names import InvalidNameError, check_file_names

    params = {k.replace("-", "_"): v for k, v in params.items()}
    source, path = params.pop("source", None), params.pop("path", None)
    if source not in SOURCES:
        raise JobParamsError(f"source must be one of {', '.join(SOURCES)}, not {source!r}")
    for key in SERVER_SET:
        if key in params:
            raise JobParamsError(f"{key} is set by the server, leave it out")
    try:
        resolved = source_path(str(path or ""))
    except ImportSourceError as e:
        raise JobParamsError(str(e)) from None
    argv = [source, str(resolved), "--out", str(workspace.root)]
    for key, value in params.items():
        if isinstance(value, (dict, list)) or "\x00" in str(value):
            raise JobParamsError(f"{key}: give a string, number or true/false")
        flag = "--" + key.replace("_", "-")
        if value is True:
            argv.append(flag)
        elif value not in (None, False, ""):
            argv.append(f"{flag}={value}")  # one word: a negative range is not an option
    parsed = command_parser("import").parse_args(argv)  # unknown options: its own message
    try:
        check_file_names(parsed)
    except InvalidNameError as e:
        raise JobParamsError(str(e)) from None
    return argv


__all__ = ["job_argv"]
