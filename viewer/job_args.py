"""A job's `params` as the command line of its `multinet-view` command, checked before it starts.

The server does not keep its own list of each command's options: it builds the command's real
argparse parser (`add_arguments` of its module) and maps `{"epochs": 3}` to `--epochs 3`, so a
new option of a command works in the API at once, and a bad one is refused with argparse's own
message (422) instead of a job that fails a second later. The workspace argument is supplied by
the server (a `workspace` param is refused, for every command), and every path-typed value, and
every other value that looks like a path, must lie inside the workspace: a refused job is never
queued, so it creates nothing anywhere.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any

from viewer.command_table import COMMANDS, JOB_COMMANDS
from viewer.names import FileName, InvalidNameError, check_file_names
from viewer.workspace import OutsideWorkspaceError, Workspace

WORKSPACE_DESTS = ("workspace", "data", "folder")  # how commands name their workspace argument
# options a kind gets unless the params say otherwise (sample writes into the workspace itself)
KIND_DEFAULTS: dict[str, dict[str, Any]] = {"sample": {"out": "."}}
# string options that may hold a path (a run or checkpoint file) besides a name
PATHLIKE: dict[str, tuple[str, ...]] = {"export": ("run", "models", "saliency"),
                                        "evaluate": ("models",)}
Scalar = str | int | float | bool | None
# kinds whose sources lie outside the workspace build their argv under their own rule
OWN_ARGV: dict[str, str] = {"import": "viewer.import_job"}


class JobParamsError(ValueError):
    """The kind or its params cannot make a valid command line; the message says why."""


class _RaisingParser(argparse.ArgumentParser):
    """An ArgumentParser that raises instead of printing usage and exiting the server."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise JobParamsError(message)

    def exit(self, status: int = 0, message: str | None = None) -> None:  # type: ignore[override]
        raise JobParamsError(message or f"argument parsing stopped (status {status})")


def command_parser(kind: str) -> argparse.ArgumentParser:
    """The argparse parser of `multinet-view <kind>`, or raise if the command is not installed."""
    module_name = COMMANDS.get(kind) if kind in JOB_COMMANDS else None
    if module_name is None:
        raise JobParamsError(f"unknown job kind {kind!r}")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name != module_name:
            raise
        raise JobParamsError(f"the {kind} command is not part of this installation yet") from None
    parser = _RaisingParser(prog=f"multinet-view {kind}", add_help=False)
    module.add_arguments(parser)
    return parser


def _actions(
    parser: argparse.ArgumentParser,
) -> tuple[list[argparse.Action], dict[str, argparse.Action]]:
    positional = [a for a in parser._actions if not a.option_strings]
    optional = {a.dest: a for a in parser._actions if a.option_strings}
    return positional, optional


def _strings(value: Any) -> list[str]:
    values = value if isinstance(value, list) else [value]
    for v in values:
        if isinstance(v, (dict, list)):
            raise JobParamsError(
                f"a param value must be a string, number or a list of them, not {v!r}"
            )
    return [str(v) for v in values]


def _option(action: argparse.Action, value: Any) -> list[str]:
    flag = max(action.option_strings, key=len)  # the long form
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        wanted = isinstance(action, argparse._StoreTrueAction)
        if not isinstance(value, bool):
            raise JobParamsError(f"{action.dest} is a switch: give true or false, not {value!r}")
        return [flag] if value == wanted else []
    if value is None or value is False:
        return []
    if isinstance(action, argparse._AppendAction):
        return [part for v in _strings(value) for part in (flag, v)]
    return [flag, *_strings(value)]


def build_argv(kind: str, params: dict[str, Any], workspace: Workspace) -> list[str]:
    """The command line (after `multinet-view <kind>`) for these params, validated."""
    if kind in OWN_ARGV:
        return importlib.import_module(OWN_ARGV[kind]).job_argv(params, workspace)
    parser = command_parser(kind)
    positional, optional = _actions(parser)
    params = {k.replace("-", "_"): v for k, v in params.items()}
    for key, value in params.items():  # no command line can hold a NUL: refuse, never queue it
        if any("\x00" in str(v) for v in [key, *(value if isinstance(value, list) else [value])]):
            raise JobParamsError(f"{key!r}: a param holds a NUL character")
    for key, value in KIND_DEFAULTS.get(kind, {}).items():
        if key in optional or any(a.dest == key for a in positional):
            params.setdefault(key, value)
    for dest in WORKSPACE_DESTS:  # the job's workspace is the server's, never a param
        if dest in params:
            raise JobParamsError(f"{dest} is set by the server, leave it out")
    given = dict(params)
    argv: list[str] = []
    for action in positional:
        if action.dest in WORKSPACE_DESTS:
            argv.append(str(workspace.root))
        elif action.dest in params:
            argv.extend(_strings(params.pop(action.dest)))
    for dest in WORKSPACE_DESTS:
        if dest in optional and dest not in params:
            argv.extend([max(optional[dest].option_strings, key=len), str(workspace.root)])
    for key, value in params.items():
        action = optional.get(key)
        if action is None or key in ("help",):
            known = ", ".join(sorted([a.dest for a in positional] + list(optional))) or "none"
            raise JobParamsError(f"{kind} has no option {key!r}; its options are: {known}")
        argv.extend(_option(action, value))
    parsed = parser.parse_args(argv)
    check_epoch(parsed)
    try:
        check_file_names(parsed)  # the CLI's own check (viewer.cli), so both refuse alike
    except InvalidNameError as e:
        raise JobParamsError(str(e)) from None
    names = {a.dest for a in parser._actions if isinstance(a.type, type)
             and issubclass(a.type, FileName)}  # the name rule said why already
    for key, value in given.items():
        if key not in names:
            check_pathlike(key, value, workspace, names_too=key in PATHLIKE.get(kind, ()))
    check_paths(parser, parsed, workspace)
    check_ray(parsed)
    return argv


def check_epoch(parsed: argparse.Namespace) -> None:
    """The trainer's rule (an epoch holds at least one batch), checked before the job queues, so
    `moments_per_epoch 32` with batch 64 is a 422 and not a job that fails a second later."""
    if getattr(parsed, "moments_per_epoch", None) is None or not hasattr(parsed, "batch_size"):
        return
    from multinet.train import check_epoch_size

    try:
        check_epoch_size(parsed.moments_per_epoch, parsed.batch_size)
    except ValueError as e:
        raise JobParamsError(str(e)) from None


def epoch_rules() -> dict[str, int]:
    """Each job kind with an epoch size and its default batch size (its parser's own default):
    what the page checks `moments per epoch` against when the batch-size field is empty."""
    rules = {}
    for kind in JOB_COMMANDS:
        try:
            optional = _actions(command_parser(kind))[1]
        except JobParamsError:
            continue
        if "moments_per_epoch" in optional and "batch_size" in optional:
            rules[kind] = int(optional["batch_size"].default)
    return rules


def check_ray(parsed: argparse.Namespace) -> None:
    """A job may start a private Ray on this machine, never join another: a Ray cluster runs
    what it is sent and sends back pickles, so only the person at the terminal picks one."""
    from viewer.cluster import JOB_ADDRESSES

    address = getattr(parsed, "ray", None)
    if address is not None and address not in JOB_ADDRESSES:
        raise JobParamsError(f"ray: a job may use {', '.join(JOB_ADDRESSES)} only, not "
                             f"{address!r}; join a cluster from the command line")


def check_pathlike(key: str, value: Any, workspace: Workspace, *, names_too: bool = True) -> None:
    """A name, or a path that stays inside the workspace (`runs/a.h5`, not `/etc/x.h5`).

    Any param's value that holds a separator or starts with `~` is a path, whatever option
    takes it, so an option added later cannot open a way out; for the options that take a run
    or model by name or path (`names_too`, PATHLIKE) a leading `.` (`../x.h5`) is one as well.
    """
    leading = (".", "~") if names_too else ("~",)
    for v in value if isinstance(value, list) else [value]:
        text = str(v)
        if "/" in text or "\\" in text or text.startswith(leading):
            try:
                workspace.resolve(text)
            except OutsideWorkspaceError as e:
                raise JobParamsError(f"{key}: {e}") from None


def check_paths(
    parser: argparse.ArgumentParser, parsed: argparse.Namespace, workspace: Workspace
) -> None:
    """Every Path-typed value must lie inside the workspace (relative ones are taken from it)."""
    for action in parser._actions:
        if action.type is not Path or action.dest in WORKSPACE_DESTS:
            continue
        value = getattr(parsed, action.dest, None)
        for v in value if isinstance(value, list) else [value]:
            if v is None:
                continue
            p = Path(v)
            try:
                if p.is_absolute():
                    if not workspace.inside(p):
                        raise OutsideWorkspaceError(f"{v} is outside the workspace")
                else:
                    workspace.resolve(str(p))
            except OutsideWorkspaceError as e:
                raise JobParamsError(f"{action.dest}: {e}") from None
