"""Which saved models a command works on: the ones named, or all, refused alike when unknown.

Shared by the offline evaluation (`evaluate`) and the closed loop (`evaluate --drive`,
`viewer/commands/drive_eval.py`), so neither command module imports the other for it.
"""

from __future__ import annotations

from pathlib import Path

from viewer.commands import CommandError


def pick_models(workspace: Path, names: list[str] | None) -> dict:
    """The workspace's models named on the command line (all when none), in that order.

    A checkpoint that cannot be read is refused when named, and left out of "all".
    """
    from multinet.checkpoints import list_models

    listed = {m.name: m for m in list_models(workspace / "models")}
    models = {n: m for n, m in listed.items() if m.error is None}
    if not models:
        raise CommandError(f"no models in {workspace / 'models'}; train one first")
    names = names or sorted(models)
    for name in names:
        if name in listed and listed[name].error is not None:
            raise CommandError(f"model {name!r} cannot be used: {listed[name].error}")
    missing = [n for n in names if n not in models]
    if missing:
        raise CommandError(f"no model named {missing[0]!r}; models: {', '.join(sorted(models))}")
    return {n: models[n] for n in names}


__all__ = ["pick_models"]
