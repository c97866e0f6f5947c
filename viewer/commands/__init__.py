"""The subcommands of `multinet-view`, one module each; see viewer/cli.py and
viewer/command_table.py."""


class CommandError(Exception):
    """A problem the user can fix; printed as one line, exit code 2."""


__all__ = ["CommandError"]
