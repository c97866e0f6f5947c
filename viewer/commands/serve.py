"""`multinet-view serve [WORKSPACE]`: the API and web page, with the Rerun and viser viewers.

Everything binds 127.0.0.1 unless `--host` says otherwise. Rerun has no port of its own: its web
viewer and recordings are served by the API on `--port`, behind the same Host and Origin checks.
viser's port follows the API's (`--port P`: viser P+3) or is given; a taken port is a one-line
error. `--port 0` picks free ports for both. Without a workspace the server uses
a copy of sample_data/ in the user's data folder, made on the first run.
"""

from __future__ import annotations

import argparse
import errno
import socket
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from viewer.commands import CommandError
from viewer.settings import DEFAULT_PORT, Settings

if TYPE_CHECKING:
    from viewer.workspace import Workspace

HELP = "serve a workspace in the browser: runs, labels, models, training, Rerun and viser views"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "workspace",
        nargs="?",
        type=Path,
        metavar="WORKSPACE",
        help="the data folder (runs/, models/, ...); default: a copy of sample_data "
        "in your user data folder",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"the API and web page port (default {DEFAULT_PORT}; 0 picks free ports)",
    )
    p.add_argument("--viser-port", type=int, help="viser port (default PORT+3)")
    p.add_argument("--no-rerun", action="store_true", help="do not start the Rerun viewer")
    p.add_argument("--no-viser", action="store_true", help="do not start viser")
    p.add_argument(
        "--max-training-jobs",
        type=int,
        default=1,
        help="training-type jobs that may run at once (default 1; the rest queue)",
    )
    p.add_argument(
        "--max-queued-jobs",
        type=int,
        default=32,
        help="jobs that may wait to start (default 32); more are refused with HTTP 429",
    )
    p.add_argument(
        "--device",
        default="auto",
        help="where models predict: auto (cuda when present), cpu, cuda (default auto)",
    )
    p.add_argument(
        "--no-int8",
        action="store_true",
        help="predict with fp32 PyTorch only (default: onnxruntime int8 where a model's int8 "
        "file passes its accuracy gate against fp32)",
    )
    p.add_argument(
        "--int8-max-abs",
        type=float,
        default=0.01,
        help="the int8 gate: 10th steer/motor within this of fp32 on 99%% of validation "
        "moments (default 0.01)",
    )
    p.add_argument(
        "--int8-loss-rel",
        type=float,
        default=0.02,
        help="the int8 gate: each mode's validation loss within this share of fp32's "
        "(default 0.02)",
    )
    p.add_argument(
        "--log-level", default="warning", choices=("critical", "error", "warning", "info", "debug")
    )


def bind(host: str, port: int, what: str) -> socket.socket:
    """A listening socket, or a CommandError that names the port and the option to change it."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        if e.errno == errno.EADDRINUSE:
            raise CommandError(
                f"port {port} on {host} ({what}) is already in use; "
                f"choose another with the option for it, or --port 0"
            ) from None
        raise CommandError(f"cannot listen on {host}:{port} ({what}): {e.strerror}") from None
    return sock


def free_port(host: str, port: int, what: str) -> int:
    """Check that a viewer's port is free (0: pick one) and return it; the viewer binds it later."""
    sock = bind(host, port, what)
    chosen = sock.getsockname()[1]
    sock.close()
    return chosen


def resolve_settings(args: argparse.Namespace, workspace: Path) -> tuple[Settings, socket.socket]:
    try:
        settings = Settings(
            workspace=workspace,
            host=args.host,
            port=args.port,
            viser_port=args.viser_port,
            rerun=not args.no_rerun,
            viser=not args.no_viser,
            max_training_jobs=args.max_training_jobs,
            max_queued_jobs=args.max_queued_jobs,
            device=args.device,
            int8=not args.no_int8,
            int8_max_abs=args.int8_max_abs,
            int8_loss_rel=args.int8_loss_rel,
        )
    except ValueError as e:
        raise CommandError(str(e)) from None
    sock = bind(settings.host, settings.port, "the API, --port")
    sock.listen(128)
    try:
        viser = None
        if settings.viser:
            viser = free_port(settings.host, settings.viser_port_effective, "viser, --viser-port")
    except CommandError:
        sock.close()
        raise
    settings = replace(
        settings,
        port=sock.getsockname()[1],
        viser_port=viser,
    )
    return settings, sock


def _remove_leftovers(workspace: Workspace) -> None:
    """Temporary files of writes that a kill interrupted (imports, trainings): gone on start."""
    removed = workspace.remove_leftovers()
    if removed:
        shown = ", ".join(str(p.relative_to(workspace.root)) for p in removed[:3])
        more = f" and {len(removed) - 3} more" if len(removed) > 3 else ""
        print(f"multinet-view: removed {len(removed)} leftover temporary file(s) of interrupted "
              f"writes: {shown}{more}", flush=True)


def run(args: argparse.Namespace, prepare=None) -> int:  # noqa: ANN001 - prepare(app): `drive`
    import uvicorn

    from viewer.app import create_app
    from viewer.workspace import Workspace, WorkspaceError, default_workspace

    try:
        if args.workspace is None:
            folder = default_workspace()
        elif not args.workspace.is_dir():
            raise WorkspaceError(
                f"no such workspace folder: {args.workspace} (make it, or leave it "
                "out to use the sample workspace)"
            )
        else:
            folder = args.workspace
        workspace = Workspace.open(folder, create=False)
    except WorkspaceError as e:
        raise CommandError(str(e)) from None
    _remove_leftovers(workspace)
    settings, sock = resolve_settings(args, workspace.root)
    app = create_app(settings)
    if prepare is not None:
        prepare(app)
    host = f"[{settings.host}]" if ":" in settings.host else settings.host
    views = []
    if settings.rerun:
        views.append(f"Rerun at /rerun/ on :{settings.port}")
    if settings.viser:
        views.append(f"viser :{settings.viser_port_effective}")
    print(
        f"multinet-view: serving {workspace.root} at http://{host}:{settings.port}/"
        + (f" ({'; '.join(views)})" if views else ""),
        flush=True,
    )
    config = uvicorn.Config(
        app,
        log_level=args.log_level,
        access_log=args.log_level == "debug",
        timeout_graceful_shutdown=5,
    )
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
    print("multinet-view: stopped", file=sys.stderr, flush=True)
    return 0
