"""The table of `multinet-view` subcommands: name -> module, and which of them a job may run.

It is its own module, below both users: the entry point (viewer/cli.py) builds its parser from
it, and the server's job queue (viewer/job_args.py) finds a job's command in it. Were it in
cli.py or the commands package, the queue would import the entry point, which imports `serve`,
which imports the app, which imports the queue: a circle.
"""

# name -> module; the order is the order `--help` lists them in
COMMANDS: dict[str, str] = {
    "serve": "viewer.commands.serve",
    "info": "viewer.commands.info",
    "validate": "viewer.commands.validate",
    "health": "viewer.commands.health",
    "curate": "viewer.commands.curate",
    "sample": "viewer.commands.sample",
    "sample-models": "viewer.commands.sample_models",
    "train": "viewer.commands.train",
    "experiment": "viewer.commands.experiment",
    "evaluate": "viewer.commands.evaluate",
    "export": "viewer.commands.export",
    "import": "viewer.commands.import_",
    "dagger": "viewer.commands.dagger",
    "export-model": "viewer.commands.export_model",
    "drive": "viewer.commands.drive",
    "sensitivity": "viewer.commands.sensitivity",
}
# commands a server job may run: never one that serves (serve, drive); import reads its source
# from under the user's home only, by its own rule (viewer/import_job.py)
JOB_COMMANDS = ("sample", "train", "experiment", "evaluate", "export", "validate", "dagger",
                "export-model", "import")

__all__ = ["COMMANDS", "JOB_COMMANDS"]
