"""`multinet-view export RUN --out FILE.rrd [--models NAME ...]`: a run as a Rerun recording.

The recording holds the run's frames, steer and motor, mode lanes and corrections, and, for each
model named, its predictions over the whole run (as series and as paths on the camera images);
see viewer/rerun_view.py. Open it with `rerun FILE.rrd`. The file appears only when complete
(written under a temporary name, then renamed), so an interrupted export leaves nothing behind.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from viewer.commands import CommandError
from viewer.commands.run_choice import run_file as _run_file
from viewer.commands.run_choice import workspace_of as _workspace_of

HELP = "export a run (and models' predictions) as a Rerun .rrd recording"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", metavar="RUN",
                   help="a run file (.h5), or a run name in the workspace's runs/")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.rrd",
                   help="the recording to write (default: WORKSPACE/recordings/<run>.rrd, or "
                        "beside the run); an existing .rrd is replaced, atomically")
    p.add_argument("--models", nargs="*", default=[], metavar="NAME",
                   help="models in WORKSPACE/models (names as `serve` lists them) or "
                        "checkpoint files (.safetensors) whose predictions to include")
    p.add_argument("--workspace", type=Path, default=None, metavar="DIR",
                   help="the data folder (default: the one holding RUN, if any)")
    p.add_argument("--stride", type=int, default=1,
                   help="frames between a moment's 10 values, as the models were trained (1)")
    p.add_argument("--batch-size", type=int, default=64,
                   help="moments per forward pass when predicting (64)")


def _find_model(name: str, models_dir: Path | None):  # -> ModelInfo
    from multinet.checkpoints import list_models

    as_path = Path(name)
    if as_path.suffix == ".safetensors":
        if not as_path.is_file():
            raise CommandError(f"no checkpoint file {as_path}")
        infos = list_models(as_path.parent)
        for info in infos:
            if as_path.resolve() in [p.resolve() for p in info.paths]:
                return info
        raise CommandError(f"{as_path} is not a multinet checkpoint")
    if models_dir is None or not models_dir.is_dir():
        raise CommandError(f"no models folder to find {name!r} in; pass --workspace DIR "
                           "or a .safetensors path")
    infos = {info.name: info for info in list_models(models_dir)}
    if name not in infos:
        known = ", ".join(sorted(infos)) or "none"
        raise CommandError(f"no model {name!r} in {models_dir} (models: {known})")
    return infos[name]


def _predictions(run_file: Path, models: list[str], models_dir: Path | None,
                 batch: int) -> dict:
    """Each model's (N, 20) predictions over the run, with a progress bar per model."""
    from tqdm import tqdm

    from multinet.checkpoints import CheckpointError, load_predictor
    from multinet.labels import effective_behavioral
    from multinet.predict import PredictionError, predict_run, run_model_modes
    from multinet.runs import Run

    with Run(run_file) as run:
        behavioral, n, names = effective_behavioral(run), len(run), run.behavioral_names
    out = {}
    for name in models:
        info = _find_model(name, models_dir)
        try:
            predictor = load_predictor(info)
        except (CheckpointError, OSError, ValueError) as e:
            raise CommandError(f"model {name!r} could not be loaded: {e}") from None
        try:
            modes = run_model_modes(info.modes, names, behavioral, model=f"model {name!r}",
                                    where=run_file.name)
        except PredictionError as e:
            raise CommandError(str(e)) from None
        with tqdm(total=n, desc=f"predict {info.name}", unit="moment") as bar:
            def step(fraction: float, bar: tqdm = bar) -> None:
                bar.update(round(fraction * n) - bar.n)

            out[info.name] = predict_run(predictor, run_file, modes, batch, step)
    return out


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.runs import RunFormatError
    from viewer.rerun_view import export_rrd

    if args.stride < 1 or args.batch_size < 1:
        raise CommandError("--stride and --batch-size must be at least 1")
    if args.workspace is not None and not args.workspace.is_dir():
        raise CommandError(f"no such workspace folder: {args.workspace}")
    run_file = _run_file(args.run, args.workspace)
    workspace = _workspace_of(run_file, args.workspace)
    out = args.out
    if out is None:
        folder = workspace / "recordings" if workspace is not None else run_file.parent
        out = folder / f"{run_file.stem}.rrd"
    if out.suffix != ".rrd":
        raise CommandError(f"--out must be an .rrd file, not {out}")
    if out.exists() and not out.is_file():
        raise CommandError(f"--out {out} is a folder; give a file name ending in .rrd")
    try:
        predictions = _predictions(run_file, list(args.models), workspace and workspace / "models",
                                   args.batch_size) if args.models else {}
        with tqdm(total=100, desc="export", unit="%") as bar:
            path = export_rrd(run_file, out, predictions=predictions, overwrite=True,
                              stride=args.stride, colors=_workspace_colors(workspace),
                              progress=lambda f: bar.update(round(f * 100) - bar.n))
    except RunFormatError as e:
        raise CommandError(str(e)) from None
    except OSError as e:
        raise CommandError(f"could not write {out}: {e.strerror or e}") from None
    _report(path, run_file, predictions)
    return 0


def _workspace_colors(workspace: Path | None) -> dict[str, str] | None:
    """Each model's palette colour among all the workspace's models, as the page shows it."""
    if workspace is None or not (workspace / "models").is_dir():
        return None
    from multinet.checkpoints import list_models
    from viewer.palette import model_colors

    try:
        return model_colors(info.name for info in list_models(workspace / "models"))
    except Exception:  # noqa: BLE001 - a bad checkpoint costs the colours, not the export
        return None


def _report(path: Path, run_file: Path, predictions: dict) -> None:
    from viewer.progress import report

    size = path.stat().st_size
    models = ", ".join(predictions) or "no models"
    print(f"{path}: {run_file.name} with {models} ({size / 1e6:.1f} MB); open with `rerun {path}`")
    report(1.0, "exported", recording=str(path), size=size, models=list(predictions))
