"""The subcommands of `multinet-view`, one module each; see viewer/cli.py.

COMMANDS is the table of them. It lives here, not in viewer/cli.py, so that the server's job
queue (viewer/job_args.py) reads it without importing the entry point, which imports `serve`,
which imports the app, which imports the job queue: a circle.
"""

# name -> module; the order is the order `--help` lists them in
COMMANDS: dict[str, str] = {
    "serve": "viewer.commands.serve",
    "info": "viewer.commands.info",
    "validate": "viewer.commands.validate",
    "sample": "viewer.commands.sample",
    "train": "viewer.commands.train",
    "experiment": "viewer.commands.experiment",
    "evaluate": "viewer.commands.evaluate",
    "export": "viewer.commands.export",
    "import": "viewer.commands.import_",
    "dagger": "viewer.commands.dagger",
    "export-model": "viewer.commands.export_model",
    "drive": "viewer.commands.drive",
}
# commands a server job may run: never one that serves (serve, drive) or reads sources from
# outside the workspace (import)
JOB_COMMANDS = ("sample", "train", "experiment", "evaluate", "export", "validate", "dagger",
                "export-model")


class CommandError(Exception):
    """A problem the user can fix; printed as one line, exit code 2."""


__all__ = ["COMMANDS", "CommandError", "JOB_COMMANDS"]
