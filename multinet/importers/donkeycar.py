"""DonkeyCar tubs (v2 and the legacy v1) -> runs, one run per recording session.

A tub v2 is `manifest.json` (inputs, types, metadata, sessions, catalog list and deleted
indexes), `catalog_N.catalog` (one JSON record a line) with `catalog_N.catalog_manifest`, and
`images/`. A tub v1 is `meta.json`, one `record_N.json` per record, images beside them, and
`exclude.json`. Records marked deleted (v2) or excluded (v1) are left out.

The translation, documented in docs/IMPORT.md:
- steer = (angle + 1) / 2 and motor = (throttle + 1) / 2, from DonkeyCar's [-1, 1];
  the angle and throttle are what drove the car: the user's in `user` mode, the pilot's
  (`pilot/angle`, `pilot/throttle`, when the tub recorded them) where the pilot drove.
- user/mode `user` -> expert, `local_angle` and `local` -> autonomous; a `user` stretch between
  two pilot stretches of one continuous recording is a human taking over: correctional.
- behavior/label (or behavior/state) -> behavioral mode, by name or through a map.
- One camera: its frame fills both sides of the stereo pair; 160x120 frames are centre-cropped
  to 168:94 and resized (multinet.ingest.fit_frame).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from multinet.importers.common import (
    LinearMap,
    ModeNames,
    SourceError,
    continuous_stretches,
    run_name,
    run_path,
)
from multinet.importers.plan import PlannedRun, Progress
from multinet.importers.sources import (
    check_member_name,
    expect,
    finite_number,
    image_size,
    inside_source,
    parse_json,
    read_image,
    read_text,
)
from multinet.ingest import FrameStream, ModeStream, SignalStream, fit_frame, ingest
from multinet.modes import OperationMode, to_segments
from multinet.runs import Encoding

IMAGE_KEY = "cam/image_array"
# Every field type a DonkeyCar writer (v1 or v2) knows; anything else is not a tub we understand.
KNOWN_TYPES = frozenset({"float", "str", "int", "boolean", "nparray", "list", "vector",
                         "image_array", "gray16_array", "image"})
DRIVE_MODES: dict[str, OperationMode] = {
    "user": OperationMode.EXPERT,
    "local_angle": OperationMode.AUTONOMOUS,  # the pilot steers, the human sets the throttle
    "local": OperationMode.AUTONOMOUS,  # the pilot steers and sets the throttle
}
DONKEY_RANGE = LinearMap(-1.0, 1.0)
MONO_TO_STEREO = ("DonkeyCar cars have one camera: its frame fills both the left and the right "
                  "image of the stereo pair (zero disparity)")


@dataclass(frozen=True)
class TubRecord:
    """One kept record: its index in the tub, session, time (s since the epoch), image, values."""

    index: int
    session: str
    timestamp: float
    image: Path
    values: Mapping[str, Any]


@dataclass(frozen=True)
class Tub:
    """A tub read and checked: kept records in index order, and how many were left out."""

    path: Path
    version: int
    inputs: tuple[str, ...]
    types: tuple[str, ...]
    records: tuple[TubRecord, ...]
    left_out: int
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def sessions(self) -> list[tuple[str, list[TubRecord]]]:
        """(session id, its records), in the order the sessions were recorded."""
        out: dict[str, list[TubRecord]] = {}
        for r in self.records:
            out.setdefault(r.session, []).append(r)
        return list(out.items())


@dataclass(frozen=True)
class DonkeyOptions:
    """How a tub becomes runs; the CLI flags of `import donkeycar` map to these fields."""

    image_key: str = IMAGE_KEY
    behavior_map: Mapping[str, str] = field(default_factory=dict)  # label or state -> mode
    default_behavioral: int = 0  # for records without a behavior label
    gap_factor: float = 2.0  # a pause longer than this many frame periods is a gap
    size: tuple[int, int] = (94, 168)
    encoding: Encoding = "jpeg"

    def __post_init__(self) -> None:
        ModeNames.behavioral(self.behavior_map)  # raises ValueError naming a bad map item
        if not self.gap_factor > 1:
            raise ValueError(f"gap_factor must be > 1 frame period, not {self.gap_factor}")


def _json(root: Path, path: Path, what: str) -> Any:
    inside_source(root, path, str(root))
    return parse_json(read_text(path, what), f"{path}: {what}")


def _strings(value: Any, where: str) -> list[str]:
    return [expect(v, str, f"{where} item") for v in expect(value, list, where)]


def _check_types(where: Path, inputs: list[str], types: list[str], image_key: str) -> None:
    inputs, types = _strings(inputs, f"{where}: inputs"), _strings(types, f"{where}: types")
    if len(inputs) != len(types):
        raise SourceError(f"{where}: {len(inputs)} inputs but {len(types)} types")
    for name, typ in zip(inputs, types, strict=True):
        if typ not in KNOWN_TYPES:
            raise SourceError(f"{where}: field {name!r} has type {typ!r}, which no DonkeyCar "
                              f"writer produces (known: {', '.join(sorted(KNOWN_TYPES))})")
    kinds = dict(zip(inputs, types, strict=True))
    for name, want in ((image_key, ("image_array", "image")), ("user/angle", ("float",)),
                       ("user/throttle", ("float",))):
        if name not in kinds:
            hint = " (choose the camera with --image-key)" if name == image_key else ""
            raise SourceError(f"{where}: the tub has no {name!r} field{hint}; it has "
                              f"{', '.join(inputs)}")
        if kinds[name] not in want:
            raise SourceError(f"{where}: field {name!r} has type {kinds[name]!r}, "
                              f"expected {' or '.join(want)}")


def read_tub(path: str | Path, image_key: str = IMAGE_KEY) -> Tub:
    """Read and check a tub (v2 if it has manifest.json, else v1 if it has meta.json)."""
    path = Path(path)
    if not path.is_dir():
        raise SourceError(f"{path}: not a folder; a DonkeyCar tub is a folder")
    if (path / "manifest.json").exists():
        tub = _read_v2(path, image_key)
    elif (path / "meta.json").exists():
        tub = _read_v1(path, image_key)
    else:
        raise SourceError(f"{path}: neither manifest.json (tub v2) nor meta.json (tub v1)")
    if not tub.records:
        raise SourceError(f"{path}: no records left to import ({tub.left_out} deleted)")
    for r in tub.records:
        inside_source(path, r.image, f"{path}: record {r.index}: image")
        if not r.image.is_file():
            raise SourceError(f"{path}: record {r.index}: image {r.image.name} is missing")
    return tub


def _read_v2(path: Path, image_key: str) -> Tub:
    manifest = path / "manifest.json"
    inside_source(path, manifest, str(path))
    lines = [ln for ln in read_text(manifest, "the tub's manifest").splitlines() if ln.strip()]
    if len(lines) < 5:
        raise SourceError(f"{manifest}: {len(lines)} lines, a tub v2 manifest has 5")
    inputs, types, metadata, _, catalogs = (
        parse_json(ln, f"{manifest}: line {n}") for n, ln in enumerate(lines[:5], 1))
    _check_types(manifest, inputs, types, image_key)
    metadata = expect(metadata, dict, f"{manifest}: line 3 (metadata)")
    catalogs = expect(catalogs, dict, f"{manifest}: line 5 (catalogs)")
    deleted = {int(finite_number(i, f"{manifest}: a deleted index")) for i in
               expect(catalogs.get("deleted_indexes", []), list, f"{manifest}: deleted_indexes")}
    records: list[TubRecord] = []
    position = 0  # DonkeyCar counts records across catalogs, in order, from 0
    for name in _strings(catalogs.get("paths", []), f"{manifest}: paths"):
        catalog = path / check_member_name(name, f"{manifest}: paths")
        inside_source(path, catalog, str(manifest))
        if not catalog.is_file():
            raise SourceError(f"{catalog}: missing (listed in manifest.json)")
        for n, line in enumerate(read_text(catalog, "a catalog").splitlines(), 1):
            if not line.strip():
                continue
            index, position = position, position + 1
            if index in deleted:
                continue
            records.append(_record_v2(path, f"{name} line {n}", index, line, image_key))
    return Tub(path, 2, tuple(inputs), tuple(types), tuple(records), len(deleted), metadata)


def _record_v2(path: Path, where: str, index: int, line: str, image_key: str) -> TubRecord:
    at = f"{path}: record {index} ({where})"
    values = expect(parse_json(line, at), dict, at)
    if "_timestamp_ms" not in values or image_key not in values:
        missing = "_timestamp_ms" if "_timestamp_ms" not in values else image_key
        raise SourceError(f"{at} has no {missing}")
    image = check_member_name(expect(values[image_key], str, f"{at}: {image_key}"), at)
    return TubRecord(index, str(values.get("_session_id", "0")),
                     finite_number(values["_timestamp_ms"], f"{at}: _timestamp_ms") / 1000.0,
                     path / "images" / image, values)


def _read_v1(path: Path, image_key: str) -> Tub:
    meta = expect(_json(path, path / "meta.json", "the tub's meta.json"), dict,
                  f"{path / 'meta.json'}")
    inputs, types = meta.get("inputs", []), meta.get("types", [])
    _check_types(path / "meta.json", inputs, types, image_key)
    inputs, types = list(inputs), list(types)
    exclude = {int(finite_number(i, f"{path / 'exclude.json'}: an index")) for i in
               expect(_json(path, path / "exclude.json", "exclude.json"), list,
                      f"{path / 'exclude.json'}")} if (path / "exclude.json").exists() else set()
    start = finite_number(meta.get("start", 0.0), f"{path / 'meta.json'}: start")
    files = sorted(path.glob("record_*.json"), key=lambda p: _v1_index(p))
    records = []
    for file in files:
        index = _v1_index(file)
        if index in exclude:
            continue
        at = f"{path}: record {index} ({file.name})"
        values = expect(_json(path, file, f"record {index}"), dict, at)
        if "milliseconds" not in values or image_key not in values:
            missing = "milliseconds" if "milliseconds" not in values else image_key
            raise SourceError(f"{at} has no {missing}")
        image = check_member_name(expect(values[image_key], str, f"{at}: {image_key}"), at)
        records.append(TubRecord(index, "0",
                                 start + finite_number(values["milliseconds"],
                                                       f"{at}: milliseconds") / 1000.0,
                                 path / Path(image).name, values))
    return Tub(path, 1, tuple(inputs), tuple(types), tuple(records),
               len(exclude & {_v1_index(f) for f in files}), meta)


def _v1_index(file: Path) -> int:
    try:
        return int(file.stem.split("_")[1])
    except (IndexError, ValueError):
        raise SourceError(f"{file}: a v1 record file is named record_<index>.json") from None


def _number(r: TubRecord, key: str) -> float:
    value = r.values.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise SourceError(f"record {r.index}: {key} is {value!r}, expected a number in [-1, 1]")
    return float(value)


def _controls(records: list[TubRecord]) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Raw angle, throttle (what drove the car) and operation mode per record, and notes."""
    angle, throttle, op = np.empty(len(records)), np.empty(len(records)), []
    fallback = 0
    for k, r in enumerate(records):
        mode = r.values.get("user/mode", "user")
        if not isinstance(mode, str) or mode not in DRIVE_MODES:
            raise SourceError(f"record {r.index}: user/mode {mode!r} is not one of "
                              f"{', '.join(DRIVE_MODES)}")
        pilot_angle = mode != "user" and r.values.get("pilot/angle") is not None
        pilot_throttle = mode == "local" and r.values.get("pilot/throttle") is not None
        fallback += (mode != "user" and not pilot_angle) + (mode == "local" and not pilot_throttle)
        angle[k] = _number(r, "pilot/angle" if pilot_angle else "user/angle")
        throttle[k] = _number(r, "pilot/throttle" if pilot_throttle else "user/throttle")
        op.append(int(DRIVE_MODES[mode]))
    notes = [f"{fallback} pilot value(s) not recorded; the user's value was used"] if fallback \
        else []
    return angle, throttle, np.asarray(op, np.int64), notes


def mark_corrections(operation: np.ndarray, timestamps: np.ndarray,
                     gap_factor: float) -> np.ndarray:
    """Expert stretches with autonomous driving on both sides (no gap between) -> correctional.

    DonkeyCar has no correction mode: a human takes over by switching to `user` and hands back
    by switching to a pilot mode. Expert driving at the start or end of a recording is not a
    correction, since there was no network to correct.
    """
    op = operation.copy()
    stretch = continuous_stretches(timestamps, gap_factor)
    for s in np.unique(stretch):
        idx = np.flatnonzero(stretch == s)
        for seg in to_segments(op[idx]):
            if seg.value == OperationMode.EXPERT and seg.start > 0 and seg.stop < idx.size:
                op[idx[seg.start : seg.stop]] = OperationMode.CORRECTIONAL
    return op


def _behavioral(tub: Tub, records: list[TubRecord], opts: DonkeyOptions) -> np.ndarray | None:
    has_label, has_state = "behavior/label" in tub.inputs, "behavior/state" in tub.inputs
    if not (has_label or has_state):
        return None
    names = ModeNames.behavioral(opts.behavior_map)
    out = np.full(len(records), opts.default_behavioral, np.int64)
    for k, r in enumerate(records):
        value = r.values.get("behavior/label") if has_label else None
        if value is None and has_state:
            value = r.values.get("behavior/state")
        if value is None:
            continue
        index = names.index(value)
        if index is None:
            raise names.unknown(value, f"record {r.index}", "--behavior-map")
        out[k] = index
    return out


def _frame_reader(tub: Path, records: list[TubRecord]) -> FrameStream:
    def get(i: int) -> np.ndarray:
        r = records[i]
        return read_image(r.image, f"{tub}: record {r.index}: image {r.image.name}")

    return FrameStream(np.array([r.timestamp for r in records]), get)


def _attrs(tub: Tub, session: str, records: list[TubRecord], opts: DonkeyOptions,
           source_hw: tuple[int, int]) -> dict[str, Any]:
    _, (top, left, ch, cw) = fit_frame(np.zeros((*source_hw, 3), np.uint8), opts.size)
    h, w = opts.size
    return {
        "car": "DonkeyCar",
        "stereo_from_mono": MONO_TO_STEREO,
        "frame_fit": (f"{source_hw[1]}x{source_hw[0]} frames: rows {top}..{top + ch - 1} and "
                      f"columns {left}..{left + cw - 1} kept (centre crop to {w}:{h}), "
                      f"then resized to {w}x{h}, bilinear"),
        "import": {
            "importer": "donkeycar", "tub_version": tub.version, "tub": tub.path.name,
            "session": session, "records": len(records), "first_record": records[0].index,
            "last_record": records[-1].index, "left_out_in_tub": tub.left_out,
            "steer": "(angle + 1) / 2, angle = user/angle, or pilot/angle where the pilot steered",
            "motor": "(throttle + 1) / 2, throttle = user/throttle, or pilot/throttle in local",
            "operation_modes": {"user": "expert", "local_angle": "autonomous",
                                "local": "autonomous",
                                "user between two pilot stretches": "correctional"},
            "behavioral_modes": dict(opts.behavior_map) or "behavior/label by name",
        },
    }


def _plan_session(tub: Tub, session: str, records: list[TubRecord], path: Path,
                  opts: DonkeyOptions) -> PlannedRun:
    t = np.array([r.timestamp for r in records])
    angle, throttle, op, notes = _controls(records)
    steer, clip_s = DONKEY_RANGE.apply(angle)
    motor, clip_m = DONKEY_RANGE.apply(throttle)
    notes += [f"{n} {name} value(s) outside [-1, 1] clipped" for name, n in
              (("angle", clip_s), ("throttle", clip_m)) if n]
    op = mark_corrections(op, t, opts.gap_factor)
    behavioral = _behavioral(tub, records, opts)
    left = _frame_reader(tub.path, records)
    source_hw = image_size(records[0].image,
                           f"record {records[0].index}: image {records[0].image.name}")
    attrs = _attrs(tub, session, records, opts, source_hw)
    label = f"{tub.path} (tub v{tub.version}, session {session})"

    def write(progress: Progress | None) -> Any:
        return ingest(
            path, left=left, right=None, steer=SignalStream(t, steer),
            motor=SignalStream(t, motor), operation=ModeStream(t, op),
            behavioral=None if behavioral is None else ModeStream(t, behavioral),
            default_behavioral=opts.default_behavioral, size=opts.size,
            gap_factor=opts.gap_factor, source=f"donkeycar tub v{tub.version}: {tub.path.name}",
            attrs=attrs, progress=progress, encoding=opts.encoding,
        )

    return PlannedRun(path, label, len(records), write, notes)


def plan_donkeycar(tub_path: str | Path, runs_dir: str | Path, *, name: str | None = None,
                   options: DonkeyOptions | None = None) -> list[PlannedRun]:
    """Read and check a tub; one planned run per session, `<name>.h5` or `<name>_sessionK.h5`.

    Raises SourceError for a damaged tub and RunExistsError when a run name is taken; nothing
    is written until a plan's `write` is called.
    """
    opts = options or DonkeyOptions()
    try:
        tub = read_tub(tub_path, opts.image_key)
    except SourceError:
        raise
    except (ValueError, TypeError, KeyError, AttributeError, RecursionError) as e:
        # each known hostile form has its own message; this says the same for any other
        raise SourceError(f"{tub_path}: not a tub this importer can read "
                          f"({type(e).__name__}: {str(e)[:200]})") from None
    base = run_name(name or tub.path.resolve().name)
    sessions = tub.sessions()
    plans = []
    for k, (session, records) in enumerate(sessions):
        stem = base if len(sessions) == 1 else f"{base}_session{k}"
        path = run_path(Path(runs_dir), stem)
        try:
            plans.append(_plan_session(tub, session, records, path, opts))
        except SourceError as e:  # record-level messages gain the tub's name
            raise SourceError(f"{tub.path}: {e}") from None
    return plans


__all__ = [
    "DRIVE_MODES",
    "DonkeyOptions",
    "Tub",
    "TubRecord",
    "mark_corrections",
    "plan_donkeycar",
    "read_tub",
]
