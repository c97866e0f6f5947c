"""`multinet-view drive WORKSPACE --model CKPT --mode furtive`: a live drive, steered live.

Serves the workspace as `serve` does and starts a live drive at once: the model drives the
simulated world at 30 Hz, streamed to the page's Drive tab, the Rerun viewer and viser. The
first browser tab that opens the Drive tab steers: hold Space (or a gamepad button) to take
over, the arrow keys to steer and speed up. The drive is written to runs/live/ when it ends
(Stop, the tab closing, --max-seconds, or Ctrl+C). See docs/LIVE_DRIVE.md.
"""

from __future__ import annotations

import argparse

from viewer.commands import CommandError

HELP = "drive the simulated world live with a model; take over from the browser (DAgger data)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from viewer.commands.serve import add_arguments as add_serve_arguments

    add_serve_arguments(p)
    g = p.add_argument_group("the live drive")
    g.add_argument("--model", default=None,
                   help="a model in WORKSPACE/models (its name); default: you drive (expert)")
    g.add_argument("--mode", default="direct", help="behavioral mode to start in (direct)")
    g.add_argument("--world-seed", type=int, default=0, help="the world driven (0)")
    g.add_argument("--condition", default="day", help="lighting-ground, e.g. day, night-wet")
    g.add_argument("--seed", type=int, default=0, help="the drive's seed: start point, noise")
    g.add_argument("--no-safety", action="store_true",
                   help="no simulated safety driver: only you correct the model")
    g.add_argument("--max-seconds", type=float, default=600.0,
                   help="the drive ends itself after this long (600)")
    g.add_argument("--unattended-s", type=float, default=120.0,
                   help="the drive ends after this long with no browser tab steering or "
                        "watching it (120: time to open the page)")


def run(args: argparse.Namespace) -> int:
    from multinet.checkpoints import list_models
    from multinet.sim import Condition, WorldError
    from viewer.commands import serve
    from viewer.live_drive import LiveConfig, LiveDriveError

    if args.workspace is None or not args.workspace.is_dir():
        raise CommandError(f"no such workspace folder: {args.workspace}; give the folder with "
                           "runs/ and models/")
    try:
        Condition.parse(args.condition)
        config = LiveConfig(model=args.model, mode=args.mode, world_seed=args.world_seed,
                            condition=args.condition, seed=args.seed, safety=not args.no_safety,
                            max_seconds=args.max_seconds, unattended_s=args.unattended_s)
    except (LiveDriveError, WorldError, ValueError) as e:
        raise CommandError(str(e)) from None
    if args.model is not None:
        names = [m.name for m in list_models(args.workspace / "models")]
        if args.model not in names:
            raise CommandError(f"no model named {args.model!r} in {args.workspace / 'models'}; "
                               f"models: {', '.join(names) or 'none (train one first)'}")

    def prepare(app) -> None:  # noqa: ANN001 - the FastAPI app, before it starts
        app.state.services.drive_autostart = config
        print("multinet-view: the live drive starts with the server; open the page's Drive tab "
              "(#drive) to steer", flush=True)

    return serve.run(args, prepare=prepare)
