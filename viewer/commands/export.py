"""`multinet-view export [FORMAT] RUN --out OUT`: a run in another tool's format.

Formats (`FORMATS`, one line each): `rrd` (a Rerun recording with models' predictions, see
viewer/rerun_view.py; the default: `export RUN --out FILE.rrd` is `export rrd RUN ...`), `mcap`
(Foxglove's schemas, multinet/exporters/mcap.py), `donkeycar` (a tub v2,
multinet/exporters/donkeycar.py). A first word that is not a format name is the run, so every
older command line works; a run named like a format is `export rrd NAME`. Each output appears
only when complete (written under a temporary name, then renamed), so an interrupted export
leaves nothing behind. What each format keeps and loses: docs/EXPORT.md.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from viewer.commands import CommandError
from viewer.commands.run_choice import run_file as _run_file
from viewer.commands.run_choice import workspace_of as _workspace_of

HELP = ("export a run as a Rerun .rrd (with models' predictions), an .mcap or a DonkeyCar tub; "
        "runs as a LeRobot dataset")


@dataclass(frozen=True)
class Format:
    """An export format: the module whose `export(ExportRequest) -> Path` writes it."""

    module: str
    out: str  # what --out is, e.g. "FILE.mcap" or "TUB" (a folder)
    suffix: str  # the output's suffix; "" for a folder
    many: bool = False  # several runs into one output
    models: bool = False  # carries models' predictions (--models)


FORMATS: dict[str, Format] = {
    "rrd": Format("viewer.rerun_view", "FILE.rrd", ".rrd", models=True),
    "mcap": Format("multinet.exporters.mcap", "FILE.mcap", ".mcap", models=True),
    "donkeycar": Format("multinet.exporters.donkeycar", "TUB", ""),
    "lerobot": Format("multinet.exporters.lerobot", "DIR", "", many=True),
}
DEFAULT_FORMAT = "rrd"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", nargs="+", metavar="[FORMAT] RUN",
                   help=f"a format ({', '.join(FORMATS)}; default {DEFAULT_FORMAT}), then a run "
                        "file (.h5) or a run name in the workspace's runs/")
    p.add_argument("--out", type=Path, default=None, metavar="OUT",
                   help="what to write: FILE.rrd (default: WORKSPACE/recordings/<run>.rrd, or "
                        "beside the run), FILE.mcap, or a new TUB folder for donkeycar; an "
                        "existing file is replaced, atomically; an existing folder never")
    p.add_argument("--models", nargs="*", default=[], metavar="NAME",
                   help="(rrd, mcap) models in WORKSPACE/models (names as `serve` lists them) or "
                        "checkpoint files (.safetensors) whose predictions to include")
    p.add_argument("--workspace", type=Path, default=None, metavar="DIR",
                   help="the data folder (default: the one holding RUN, if any)")
    p.add_argument("--stride", type=int, default=1,
                   help="frames between a moment's 10 values, as the models were trained (1)")
    p.add_argument("--batch-size", type=int, default=64,
                   help="moments per forward pass when predicting (64)")
    p.add_argument("--saliency", default=None, metavar="NAME",
                   help="add this model's saliency maps (gradient x input, each frame's own "
                        "mode) as an image layer over the frames at t")
    p.add_argument("--saliency-every", type=int, default=5, metavar="K",
                   help="maps at every K-th frame (5); each costs a backward pass, about 0.1 "
                        "to 0.3 s on a CPU")
    p.add_argument("--saliency-output", choices=("steer", "motor"), default="steer",
                   help="which output the maps explain: the 10th steer or motor (steer)")
    p.add_argument("--codec", choices=("av1", "h264"), default=None,
                   help="(lerobot) the videos' codec: av1 (lerobot's own, smaller; the default) "
                        "or h264 (plays in every browser)")


def split_format(words: list[str]) -> tuple[str, list[str]]:
    """(format, runs) from the positional words: a leading format name, else rrd."""
    if words and words[0] in FORMATS:
        if len(words) == 1:
            raise CommandError(f"export {words[0]} needs a RUN (a run named {words[0]!r}: "
                               f"export {DEFAULT_FORMAT} {words[0]})")
        return words[0], words[1:]
    return DEFAULT_FORMAT, words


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


def _saliency(run_file: Path, name: str, models_dir: Path | None, every: int,
              output: str) -> dict:
    """{model: (frames, maps)} for the recording's saliency layer, with a progress bar."""
    import numpy as np
    from tqdm import tqdm

    from multinet.checkpoints import CheckpointError, load_predictor
    from multinet.labels import effective_behavioral
    from multinet.predict import PredictionError, run_model_modes
    from multinet.runs import Run
    from multinet.saliency import SaliencyError, run_saliency

    info = _find_model(name, models_dir)
    with Run(run_file) as run:
        behavioral, n, names = effective_behavioral(run), len(run), run.behavioral_names
    try:
        predictor = load_predictor(info)
        modes = run_model_modes(info.modes, names, behavioral, model=f"model {name!r}",
                                where=run_file.name)
    except (CheckpointError, OSError, ValueError, PredictionError) as e:
        raise CommandError(f"saliency of model {name!r}: {e}") from None
    frames = np.arange(0, n, every)
    with tqdm(total=len(frames), desc=f"saliency {info.name}", unit="moment") as bar:
        try:
            heat = run_saliency(predictor, run_file, modes, frames, output,
                                lambda f: bar.update(round(f * len(frames)) - bar.n))
        except SaliencyError as e:
            raise CommandError(str(e)) from None
    return {info.name: (frames, heat)}


def run(args: argparse.Namespace) -> int:
    import importlib

    from tqdm import tqdm

    from multinet.exporters import ExportError, ExportRequest
    from multinet.labels import LabelFormatError
    from multinet.runs import Run, RunFormatError, too_short
    from multinet.trajectory import ParamsError

    fmt_name, names = split_format(list(args.run))
    fmt = FORMATS[fmt_name]
    if args.stride < 1 or args.batch_size < 1 or args.saliency_every < 1:
        raise CommandError("--stride, --batch-size and --saliency-every must be at least 1")
    if args.saliency and fmt_name != "rrd":
        raise CommandError(f"export {fmt_name} carries no saliency maps; leave out --saliency")
    if args.workspace is not None and not args.workspace.is_dir():
        raise CommandError(f"no such workspace folder: {args.workspace}")
    if len(names) > 1 and not fmt.many:
        raise CommandError(f"export {fmt_name} takes one RUN, not {len(names)}")
    if args.models and not fmt.models:
        raise CommandError(f"export {fmt_name} carries no predictions; leave out --models")
    if args.codec and fmt_name != "lerobot":
        raise CommandError(f"export {fmt_name} writes no video; leave out --codec")
    run_files = [_run_file(name, args.workspace) for name in names]
    if len({f.resolve() for f in run_files}) != len(run_files):
        raise CommandError(f"a run is named twice; export {fmt_name} takes each run once")
    for f in run_files:  # a damaged run is one line before any bar starts
        try:
            with Run(f) as r:
                short = too_short(len(r))
        except RunFormatError as e:
            raise CommandError(str(e)) from None
        if short:  # the rule import applies: what no importer takes back is not written
            raise CommandError(f"{f}: {short}; nothing to export")
    workspace = _workspace_of(run_files[0], args.workspace)
    out = _out_path(args.out, fmt_name, fmt, run_files[0], workspace)
    try:
        predictions = _predictions(run_files[0], list(args.models),
                                   workspace and workspace / "models",
                                   args.batch_size) if args.models else {}
        saliency = _saliency(run_files[0], args.saliency, workspace and workspace / "models",
                             args.saliency_every, args.saliency_output) if args.saliency else None
        module = importlib.import_module(fmt.module)
        with tqdm(total=100, desc=f"export {fmt_name}", unit="%") as bar:
            request = ExportRequest(
                tuple(run_files), out, predictions=predictions, stride=args.stride,
                colors=_workspace_colors(workspace) if fmt_name == "rrd" else None,
                saliency=saliency, codec=args.codec,
                progress=lambda f: bar.update(round(f * 100) - bar.n))
            path = module.export(request)
    except (RunFormatError, ExportError, LabelFormatError, ParamsError) as e:
        raise CommandError(str(e)) from None  # a damaged run, labels sidecar or car attributes
    except OSError as e:
        raise CommandError(f"could not write {out}: {e.strerror or e}") from None
    _report(path, fmt_name, run_files, predictions)
    return 0


def _out_path(given: Path | None, fmt_name: str, fmt: Format, run_file: Path,
              workspace: Path | None) -> Path:
    """--out checked against the format; the .rrd default is WORKSPACE/recordings/<run>.rrd."""
    if given is None:
        if fmt_name != "rrd":
            raise CommandError(f"export {fmt_name} needs --out {fmt.out}")
        folder = workspace / "recordings" if workspace is not None else run_file.parent
        return folder / f"{run_file.stem}.rrd"
    if fmt.suffix and given.suffix != fmt.suffix:
        raise CommandError(f"--out must be an {fmt.suffix} file, not {given}")
    if fmt.suffix and given.exists() and not given.is_file():
        raise CommandError(f"--out {given} is a folder; give a file name ending in {fmt.suffix}")
    if not fmt.suffix and given.exists():
        raise CommandError(f"--out {given} exists; a {fmt_name} export writes a new folder")
    return given


def _workspace_colors(workspace: Path | None) -> dict[str, str] | None:
    """Each model's palette colour among all the workspace's models, as the page shows it."""
    if workspace is None or not (workspace / "models").is_dir():
        return None
    from multinet.checkpoints import list_models
    from viewer.model_colours import model_colours

    try:
        names = [info.name for info in list_models(workspace / "models")]
        return model_colours(workspace / "models", names)
    except Exception:  # noqa: BLE001 - a bad checkpoint costs the colours, not the export
        return None


def _report(path: Path, fmt_name: str, run_files: list[Path], predictions: dict) -> None:
    from viewer.progress import report

    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.is_dir() \
        else path.stat().st_size
    models = ", ".join(predictions) or "no models"
    runs = ", ".join(f.name for f in run_files)
    how = {"rrd": f"open with `rerun {path}`", "mcap": "open with Foxglove or `mcap info`",
           "donkeycar": "a DonkeyCar tub v2"}.get(fmt_name, fmt_name)
    if fmt_name == "lerobot":
        how = _lerobot_summary(path)
    print(f"{path}: {runs} with {models} ({size / 1e6:.1f} MB); {how}")
    extra = {"recording": str(path)} if fmt_name == "rrd" else {"output": str(path)}
    report(1.0, "exported", **extra, format=fmt_name, size=size, models=list(predictions))


def _lerobot_summary(path: Path) -> str:
    """What the dataset just written holds, from its own meta/info.json."""
    import json

    info = json.loads((path / "meta" / "info.json").read_text())
    codecs = {f.get("info", {}).get("video.codec") for f in info["features"].values()
              if f.get("dtype") == "video"} - {None}
    video = f", {'/'.join(sorted(codecs))} video" if codecs else ""
    return (f"a LeRobot {info['codebase_version']} dataset, {info['total_episodes']} episode(s), "
            f"{info['total_frames']} frames{video}")
