"""What the DonkeyCar and ROS importers share: the error type, value maps, mode names, run names.

Importers turn a peer's recording into `multinet.ingest` streams; everything here is about the
translation (a signal's range onto [0, 1], a recorded mode's name onto ours), none about files.
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from multinet.modes import BEHAVIORAL_NAMES, OPERATION_NAMES, OperationMode
from multinet.runs import RUN_SUFFIX


class SourceError(ValueError):
    """A recording cannot be imported; the message names the record or topic and the fix."""


class RunExistsError(FileExistsError):
    """The run an import would write exists already; runs are never overwritten."""


@dataclass(frozen=True)
class LinearMap:
    """Maps a raw signal linearly onto [0, 1]: `lo` -> 0, `hi` -> 1, clipped outside.

    A reversed range (lo > hi) flips the direction, e.g. `1,-1` for a ROS car whose positive
    steering angle turns left (REP 103), since the run's steer 0 is full left.
    """

    lo: float = -1.0
    hi: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.lo) and np.isfinite(self.hi)) or self.lo == self.hi:
            raise ValueError(f"a range needs two different finite ends, not {self.lo},{self.hi}")

    @staticmethod
    def parse(text: str) -> LinearMap:
        """'LO,HI' (e.g. '-1,1' or '1000,2000') as a LinearMap; ValueError naming the text."""
        parts = text.split(",")
        try:
            lo, hi = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"range {text!r} must be two numbers LO,HI, e.g. -1,1") from None
        return LinearMap(lo, hi)

    def apply(self, raw: np.ndarray) -> tuple[np.ndarray, int]:
        """(values in [0, 1], how many raw values fell outside the range and were clipped)."""
        u = (np.asarray(raw, np.float64) - self.lo) / (self.hi - self.lo)
        outside = int(((u < 0) | (u > 1)).sum())
        return np.clip(u, 0.0, 1.0), outside

    def __str__(self) -> str:
        return f"{self.lo:g} -> 0, {self.hi:g} -> 1"

    @property
    def flag_text(self) -> str:
        """The range as its flag takes it, e.g. '-1,1'."""
        return f"{self.lo:g},{self.hi:g}"


@dataclass(frozen=True)
class ChosenRange:
    """The range a signal is read with, and where it came from (for --list and the report).

    `assumed` is True when no flag and no metadata gave it (a default): then a value outside it
    means the assumption is wrong, and the import is refused (`refuse_outside`) rather than
    clipping a whole recording to one end, as a [-1, 1] signal read as [0, 1] would be.
    """

    map: LinearMap
    source: str  # e.g. "--steer-range", "meta/info.json", "default: DonkeyCar's -1,1"
    assumed: bool

    def __str__(self) -> str:
        return f"{self.map.flag_text} ({self.source})"


def refuse_outside(raw: np.ndarray, chosen: ChosenRange, what: str, flag: str) -> None:
    """SourceError naming `what`, its observed min/max and `flag` when an assumed range is wrong.

    Ranges given by a flag or stated by the recording are trusted: values outside them are
    clipped and counted (LinearMap.apply). Values within float32 rounding of an end are inside.
    """
    if not chosen.assumed:
        return
    v = np.asarray(raw, np.float64)
    v = v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = sorted((chosen.map.lo, chosen.map.hi))
    tol = 1e-6 * (hi - lo)
    if v.min() < lo - tol or v.max() > hi + tol:
        raise SourceError(
            f"{what}: values span {v.min():g}..{v.max():g}, outside the assumed range "
            f"{chosen.map.flag_text} ({chosen.source}); pass {flag} LO,HI with the range the "
            f"recording uses (e.g. {flag} {v.min():g},{v.max():g})")


def range_line(role: str, source: str, chosen: ChosenRange, lo: float, hi: float) -> str:
    """What `--list` says of a signal: its source, range, observed values and, where an import
    would be refused, the flag to pass."""
    line = f"{role}: {source} read as {chosen}; values {lo:g}..{hi:g}"
    try:
        refuse_outside(np.array([lo, hi]), chosen, role, f"--{role}-range")
    except SourceError:
        line += f": outside it, the import stops; pass --{role}-range {lo:g},{hi:g}"
    return line


# Words other tools use for who drives; our own names are accepted too.
OPERATION_ALIASES: dict[str, OperationMode] = {
    "user": OperationMode.EXPERT, "manual": OperationMode.EXPERT, "human": OperationMode.EXPERT,
    "teleop": OperationMode.EXPERT,
    "local": OperationMode.AUTONOMOUS, "local_angle": OperationMode.AUTONOMOUS,
    "pilot": OperationMode.AUTONOMOUS, "auto": OperationMode.AUTONOMOUS,
    "correction": OperationMode.CORRECTIONAL, "override": OperationMode.CORRECTIONAL,
}


@dataclass(frozen=True)
class ModeNames:
    """Turns recorded mode values (names, aliases, integers) into indices of `names`.

    `mapping` (recorded value as text -> one of `names`) is consulted first, then the names
    themselves (any case), then `aliases`, then an integer in range as the index itself.
    """

    kind: str  # "behavioral" or "operation", for messages
    names: tuple[str, ...]
    mapping: Mapping[str, str]
    aliases: Mapping[str, int]

    @staticmethod
    def behavioral(mapping: Mapping[str, str] | None = None) -> ModeNames:
        return ModeNames("behavioral", BEHAVIORAL_NAMES, _checked("behavioral", BEHAVIORAL_NAMES,
                                                                   mapping), {})

    @staticmethod
    def operation(mapping: Mapping[str, str] | None = None) -> ModeNames:
        aliases = {k: int(v) for k, v in OPERATION_ALIASES.items()}
        return ModeNames("operation", OPERATION_NAMES, _checked("operation", OPERATION_NAMES,
                                                                 mapping), aliases)

    def index(self, value: object) -> int | None:
        """The mode index of a recorded value, or None when it means nothing known."""
        text = str(value).strip()
        if text in self.mapping:
            return self.names.index(self.mapping[text])
        low = text.lower()
        if low in self.names:
            return self.names.index(low)
        if low in self.aliases:
            return self.aliases[low]
        if isinstance(value, (int, np.integer)) and 0 <= int(value) < len(self.names):
            return int(value)
        return None

    def unknown(self, value: object, where: str, flag: str) -> SourceError:
        item = f"{str(value).strip() or 'VALUE'}={self.names[0]}"  # quoted: tasks have spaces
        return SourceError(
            f"{where}: {value!r} is not a {self.kind} mode ({', '.join(self.names)}); "
            f"map it with {flag} {shlex.quote(item)}"
        )


def _checked(kind: str, names: tuple[str, ...], mapping: Mapping[str, str] | None) -> dict:
    out = {}
    for key, name in (mapping or {}).items():
        if name.strip().lower() not in names:
            raise ValueError(f"{kind} map {key}={name}: {name!r} is not one of {', '.join(names)}")
        out[str(key).strip()] = name.strip().lower()
    return out


def parse_mode_map(text: str | None) -> dict[str, str]:
    """'A=direct,B=follow' as {'A': 'direct', 'B': 'follow'}; ValueError naming a bad item."""
    out: dict[str, str] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise ValueError(f"map item {item!r} must be VALUE=MODE, e.g. Left_Lane=direct")
        out[key.strip()] = value.strip()
    return out


def parse_index_list(text: str) -> frozenset[int]:
    """'0,2-5' as {0, 2, 3, 4, 5}; ValueError naming a bad item."""
    out: set[int] = set()
    for item in text.split(","):
        a, sep, b = item.strip().partition("-")
        try:
            lo, hi = int(a), int(b) if sep else int(a)
        except ValueError:
            raise ValueError(f"episode list item {item!r} must be N or A-B, e.g. 0,2-5") from None
        if lo < 0 or hi < lo:
            raise ValueError(f"episode list item {item!r}: A-B needs 0 <= A <= B")
        out.update(range(lo, hi + 1))
    return frozenset(out)


def run_name(text: str) -> str:
    """A file-safe run name from a tub folder or bag name: letters, digits, '-', '_', '.'."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._")
    return name or "run"


def run_path(runs_dir: Path, name: str) -> Path:
    """WORKSPACE/runs/<name>.h5, refused when it exists: a run is never overwritten."""
    path = runs_dir / f"{name}{RUN_SUFFIX}"
    if path.exists():
        raise RunExistsError(f"{path} exists; runs are never overwritten (pick another --name)")
    return path


def continuous_stretches(timestamps: np.ndarray, gap_factor: float) -> np.ndarray:
    """A stretch number per sample: it goes up at every gap longer than gap_factor periods."""
    t = np.asarray(timestamps, np.float64)
    if t.size < 2:
        return np.zeros(t.size, np.int64)
    d = np.diff(t)
    return np.concatenate(([0], np.cumsum(d > gap_factor * np.median(d))))


__all__ = [
    "ChosenRange",
    "LinearMap",
    "ModeNames",
    "OPERATION_ALIASES",
    "RunExistsError",
    "SourceError",
    "continuous_stretches",
    "parse_index_list",
    "parse_mode_map",
    "range_line",
    "refuse_outside",
    "run_name",
    "run_path",
]
