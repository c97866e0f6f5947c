"""The dataset health report: what in a run would mislead training, found before training.

Per run and per behavioral mode: time, moments usable for training, correction density; and
findings, each a frame range [start, stop) with its kind, mode and one line of words:

- `still`: the car stands (speed, or motor near 0.5 where no speed is recorded) for long;
- `jerk`: steer or motor changes direction faster than a hand or the experts ever do;
- `gap`: timestamps jump (dropped frames), so no moment spans the gap;
- `flicker`: a behavioral-mode segment too short to be a driving style (a mis-click);
- `lead`: "follow" where the run records no lead car, or a lead car followed under another mode;
- `speed`: a stretch whose speed is unlike its mode's usual speed in this workspace.

The speed profile of each mode is learnt from the workspace itself: a histogram of the motor
command (averaged over SPEED_WINDOW_S) over every person-driven frame of every run. A run is
judged against the other runs' histogram (leave one out), so a mislabelled stretch does not
widen the very profile it is judged by. Pure numpy over signals and effective labels; nothing
here knows of HTTP, the page or the CLI.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from multinet.labels import Labels, load_labels
from multinet.modes import frame_durations, to_segments
from multinet.moments import gap_frames, valid_moments
from multinet.provenance import excluded_frames
from multinet.run_signals import optional_signal, recorded_speed
from multinet.runs import Run

STILL_SECONDS = 2.0
"""A stop longer than this is a finding: the sim's safety driver calls 2 s standing "stalled",
and a stopped car's frames teach a policy to stand (every sample run starts with 0.2 s)."""
STILL_SPEED = 0.15
"""m/s below which the car stands, where the run records its speed (the safety driver's rule)."""
STILL_MOTOR = 0.02
"""|motor - 0.5| below which the car is taken to stand where no speed is recorded: 0.02 is
about 0.36 m/s on the 9 m/s scale, slower than any expert drives (furtive: 0.75 m/s)."""

JERK_WINDOW_S = 0.5
"""Jerk is measured as the RMS of the command's second derivative over this window, so one
noisy sample is not a span but half a second of jitter is."""
JERK_LIMIT = 250.0
"""units/s^2 of steer or motor (RMS over JERK_WINDOW_S): about twice the sharpest the sample's
experts and its safety driver reach (128 /s^2 steer, taking over in sim-07); a hand-held
controller's dropout or a bad resample flips between extremes and measures several hundred."""

FLICKER_SECONDS = 1.0
"""A behavioral-mode segment shorter than this, between others, is flicker: a person does not
change driving style for less than a second, and a moment's targets already span 0.33 s."""

LEAD_MIN_SECONDS = 0.5
"""A follow-without-lead (or lead-without-follow) stretch shorter than this is not reported:
the lead car appears or vanishes at a mode change, and labels are drawn by hand."""

SPEED_WINDOW_S = 2.0
"""The motor command is averaged over this window before comparing it with a mode's profile:
speed is a style held over seconds, not a per-frame value (the experts' noise is faster)."""
SPEED_MIN_SECONDS = 2.0
"""A stretch outside the profile must last this long to be reported."""
SPEED_TAIL = 0.005
"""The profile's usual range is its 0.5 % .. 99.5 % quantiles: a run's start from standstill
and a few braking seconds stay inside, as the workspace's clean runs all contain them."""
SPEED_MARGIN = 0.01
"""Motor units (about 0.18 m/s) beyond the usual range before a stretch is reported."""
PROFILE_BINS = 200
"""Histogram bins over motor 0..1 (0.005 motor, 0.09 m/s each: finer than SPEED_MARGIN)."""
PROFILE_MIN_SECONDS = 20.0
"""A mode needs this much person-driven time in the other runs before it has a profile."""

PERSON = ("expert", "correctional")  # who drove frames a profile learns from and training uses


@dataclass(frozen=True)
class Finding:
    """One thing to look at: frames [start, stop) of a run, their mode, and why."""

    kind: str
    start: int
    stop: int
    mode: str
    message: str


@dataclass(frozen=True)
class ModeHealth:
    """One behavioral mode within a run (or summed over the workspace)."""

    mode: str
    seconds: float
    usable_moments: int
    correction_seconds: float
    findings: int


@dataclass(frozen=True)
class RunHealth:
    """The report of one run."""

    run: str
    frames: int
    seconds: float
    usable_moments: int
    corrections: int
    corrections_per_minute: float
    correction_seconds: float
    excluded_frames: int
    modes: list[ModeHealth]
    findings: list[Finding] = field(default_factory=list)

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class RunData:
    """What the report reads of one run: its signals, effective labels and exclusions."""

    name: str
    timestamps: np.ndarray
    steer: np.ndarray
    motor: np.ndarray
    behavioral: np.ndarray  # effective, indices into behavioral_names
    operation: np.ndarray
    excluded: np.ndarray  # (n,) bool
    behavioral_names: tuple[str, ...]
    operation_names: tuple[str, ...]
    speed: np.ndarray | None = None  # m/s, when the run records it (sim/speed)
    has_lead: np.ndarray | None = None  # (n,) bool, when the run records a lead car (sim/lead)

    @staticmethod
    def of(name: str, run: Run, labels: Labels | None = None) -> RunData:
        labels = load_labels(run) if labels is None else labels
        n = len(run)
        return RunData(
            name=name,
            timestamps=np.asarray(run.timestamps, dtype=np.float64),
            steer=np.asarray(run.steer, dtype=np.float64),
            motor=np.asarray(run.motor, dtype=np.float64),
            behavioral=labels.apply_to(run.behavioral),
            operation=np.asarray(run.operation),
            excluded=excluded_frames(labels, n),
            behavioral_names=run.behavioral_names,
            operation_names=run.operation_names,
            speed=recorded_speed(run),
            has_lead=_lead(run, n),
        )

    def __len__(self) -> int:
        return len(self.timestamps)

    def mode_name(self, index: int) -> str:
        names = self.behavioral_names
        return names[index] if 0 <= index < len(names) else str(index)

    def period(self) -> float:
        """The median frame period: dropped frames do not move it. A file whose timestamps
        make no period (equal, NaN: the file is untrusted) is taken at 30 Hz."""
        gaps = np.diff(self.timestamps)
        period = float(np.median(gaps)) if gaps.size else 0.0
        return period if np.isfinite(period) and period > 1e-6 else 1 / 30

    def frames(self, seconds: float) -> int:
        return max(1, round(seconds / self.period()))

    def person(self) -> np.ndarray:
        """(n,) bool: frames a person drove (the ones training learns from)."""
        ids = [i for i, n in enumerate(self.operation_names) if n in PERSON]
        return np.isin(self.operation, ids)


def _lead(run: Run, n: int) -> np.ndarray | None:
    lead = optional_signal(run, "sim/lead", (n, 2))
    return None if lead is None else ~np.isnan(lead[:, 0])


def spans(mask: np.ndarray, min_frames: int = 1) -> list[tuple[int, int]]:
    """The maximal [start, stop) runs of True in `mask` at least `min_frames` long."""
    return [(s.start, s.stop) for s in to_segments(np.asarray(mask, dtype=np.uint8))
            if s.value == 1 and s.length >= min_frames]


def _rolling_mean(x: np.ndarray, w: int) -> np.ndarray:
    """Centred mean over w frames, one value per frame (the window shrinks at the ends)."""
    c = np.concatenate(([0.0], np.cumsum(x)))
    i = np.arange(len(x))
    lo, hi = np.clip(i - w // 2, 0, len(x)), np.clip(i - w // 2 + w, 0, len(x))
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def _seconds(d: RunData, start: int, stop: int) -> float:
    return float(frame_durations(d.timestamps)[start:stop].sum())


def _mode_at(d: RunData, start: int, stop: int) -> str:
    """The mode most of frames [start, stop) carry."""
    values = np.bincount(d.behavioral[start:stop], minlength=1)
    return d.mode_name(int(values.argmax()))


def stills(d: RunData) -> list[Finding]:
    """Stretches the car stands for longer than STILL_SECONDS."""
    if d.speed is not None:
        still, how = d.speed < STILL_SPEED, f"below {STILL_SPEED} m/s"
    else:
        still, how = np.abs(d.motor - 0.5) < STILL_MOTOR, "motor at stop (0.5)"
    return [Finding("still", a, b, _mode_at(d, a, b),
                    f"the car stands ({how}) for {_seconds(d, a, b):.1f} s")
            for a, b in spans(still, d.frames(STILL_SECONDS) + 1)]


def jerks(d: RunData) -> list[Finding]:
    """Spans where steer or motor's RMS second derivative exceeds JERK_LIMIT."""
    out = []
    if len(d) < 3:
        return out
    dt = d.period()
    w = d.frames(JERK_WINDOW_S)
    for name, x in (("steer", d.steer), ("motor", d.motor)):
        acc = np.zeros(len(x))
        acc[1:-1] = np.diff(x, 2) / dt**2
        rms = np.sqrt(_rolling_mean(acc**2, w))
        for a, b in spans(rms > JERK_LIMIT):
            peak = float(rms[a:b].max())
            out.append(Finding("jerk", a, b, _mode_at(d, a, b),
                               f"{name} jerks for {_seconds(d, a, b):.1f} s (up to {peak:.0f}/s², "
                               f"limit {JERK_LIMIT:.0f})"))
    return out


def gaps(d: RunData) -> list[Finding]:
    """Timestamp gaps over two frame periods (the rule moments use), each as frames [i, i+2)."""
    out = []
    period = d.period()
    for i in np.flatnonzero(gap_frames(d.timestamps)):
        gap = float(d.timestamps[i + 1] - d.timestamps[i])
        lost = max(round(gap / period) - 1, 1)
        out.append(Finding("gap", int(i), int(i) + 2, _mode_at(d, int(i), int(i) + 2),
                           f"{gap:.2f} s between frames {i} and {i + 1}: about {lost} frames "
                           "dropped"))
    return out


def flicker(d: RunData) -> list[Finding]:
    """Behavioral-mode segments shorter than FLICKER_SECONDS, in runs with more than one."""
    segs = to_segments(d.behavioral)
    if len(segs) < 2:
        return []
    short = d.frames(FLICKER_SECONDS)
    return [Finding("flicker", s.start, s.stop, d.mode_name(s.value),
                    f"{d.mode_name(s.value)} for only {_seconds(d, s.start, s.stop):.2f} s "
                    f"({s.length} frames) between other modes")
            for s in segs if s.length < short]


def lead(d: RunData) -> list[Finding]:
    """"follow" without the lead car the run records, or a recorded lead car under another mode."""
    if d.has_lead is None or "follow" not in d.behavioral_names:
        return []
    follow = d.behavioral == d.behavioral_names.index("follow")
    n = d.frames(LEAD_MIN_SECONDS)
    out = [Finding("lead", a, b, "follow",
                   f"labelled follow for {_seconds(d, a, b):.1f} s but no lead car is recorded")
           for a, b in spans(follow & ~d.has_lead, n)]
    out += [Finding("lead", a, b, _mode_at(d, a, b),
                    f"a lead car drives ahead for {_seconds(d, a, b):.1f} s but the frames are "
                    f"labelled {_mode_at(d, a, b)}, not follow")
            for a, b in spans(~follow & d.has_lead, n)]
    return out


# ---------------------------------------------------------------------------------------------
# Speed profiles, learnt from the workspace.

Histograms = dict[str, np.ndarray]  # mode name -> (PROFILE_BINS,) float64 seconds per motor bin


def _windowed_motor(d: RunData) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: motor averaged over SPEED_WINDOW_S, and whether that window is one mode and
    all person-driven, not excluded (the frames a profile learns from)."""
    w = d.frames(SPEED_WINDOW_S)
    mean = _rolling_mean(d.motor, w)
    change = np.concatenate(([0.0], (np.diff(d.behavioral.astype(np.int64)) != 0).astype(float)))
    mixed = _rolling_mean(change, w) > 0  # a mode change inside the window
    clean = _rolling_mean((d.person() & ~d.excluded).astype(float), w) >= 1.0 - 1e-9
    return mean, ~mixed & clean


def histograms(d: RunData) -> Histograms:
    """This run's share of the workspace's speed profiles: seconds per motor bin, per mode."""
    mean, ok = _windowed_motor(d)
    dur = frame_durations(d.timestamps)
    ok &= np.isfinite(mean) & np.isfinite(dur) & (dur > 0)  # an untrusted file's NaNs: no bin
    bins = np.clip((np.where(ok, mean, 0) * PROFILE_BINS).astype(np.int64), 0, PROFILE_BINS - 1)
    out: Histograms = {}
    for m in np.unique(d.behavioral[ok]):
        sel = ok & (d.behavioral == m)
        out[d.mode_name(int(m))] = np.bincount(bins[sel], weights=dur[sel],
                                               minlength=PROFILE_BINS)
    return out


def add(a: Histograms, b: Histograms, sign: float = 1.0) -> Histograms:
    """a + sign * b, mode by mode."""
    out = {k: v.copy() for k, v in a.items()}
    for k, v in b.items():
        out[k] = out.get(k, np.zeros(PROFILE_BINS)) + sign * v
    return out


def usual_range(hist: np.ndarray) -> tuple[float, float] | None:
    """The SPEED_TAIL .. 1 - SPEED_TAIL quantiles of a motor histogram, or None when thin."""
    total = float(hist.sum())
    if total < PROFILE_MIN_SECONDS:
        return None
    cdf = np.cumsum(np.clip(hist, 0, None)) / total
    lo = int(np.searchsorted(cdf, SPEED_TAIL))
    hi = int(np.searchsorted(cdf, 1.0 - SPEED_TAIL))
    return lo / PROFILE_BINS, (hi + 1) / PROFILE_BINS


def speed_profile(d: RunData, profiles: Histograms) -> list[Finding]:
    """Stretches whose windowed motor lies outside their mode's usual range in `profiles`."""
    mean, _ = _windowed_motor(d)
    person = d.person()
    ranges = {m: usual_range(h) for m, h in profiles.items()}
    out = []
    for m in np.unique(d.behavioral):
        name = d.mode_name(int(m))
        band = ranges.get(name)
        if band is None:
            continue
        lo, hi = band
        outside = (mean < lo - SPEED_MARGIN) | (mean > hi + SPEED_MARGIN)
        off = (d.behavioral == m) & person & outside
        for a, b in spans(off, d.frames(SPEED_MIN_SECONDS)):
            seen = float(np.median(mean[a:b]))
            fits = [k for k, r in ranges.items() if r is not None and k != name
                    and r[0] <= seen <= r[1]]
            like = f"; that is usual for {' or '.join(fits)}" if fits else ""
            out.append(Finding("speed", a, b, name,
                               f"labelled {name} but driven at motor {seen:.3f} for "
                               f"{_seconds(d, a, b):.1f} s; {name} is usually {lo:.3f}-{hi:.3f} "
                               f"in this workspace{like}"))
    return out


# ---------------------------------------------------------------------------------------------
# The report.


def run_health(d: RunData, profiles: Histograms) -> RunHealth:
    """One run's numbers and findings, its speed judged against `profiles` (the other runs)."""
    findings = [*stills(d), *jerks(d), *gaps(d), *flicker(d), *lead(d), *speed_profile(d, profiles)]
    findings.sort(key=lambda f: (f.start, f.kind))
    dur = frame_durations(d.timestamps)
    correctional = np.isin(d.operation, [i for i, n in enumerate(d.operation_names)
                                         if n == "correctional"])
    moments = valid_moments(d.timestamps, d.person(), stride=1, excluded=d.excluded)
    seconds = float(dur.sum())
    corrections = len(spans(correctional))
    modes = []
    for m, name in enumerate(d.behavioral_names):
        sel = d.behavioral == m
        modes.append(ModeHealth(
            mode=name,
            seconds=float(dur[sel].sum()),
            usable_moments=int((d.behavioral[moments] == m).sum()),
            correction_seconds=float(dur[sel & correctional].sum()),
            findings=sum(f.mode == name for f in findings),
        ))
    return RunHealth(
        run=d.name,
        frames=len(d),
        seconds=seconds,
        usable_moments=int(len(moments)),
        corrections=corrections,
        corrections_per_minute=corrections / (seconds / 60) if seconds > 0 else 0.0,
        correction_seconds=float(dur[correctional].sum()),
        excluded_frames=int(d.excluded.sum()),
        modes=modes,
        findings=findings,
    )


def run_histograms(name: str, path: str) -> Histograms:
    """One run's speed histograms, read from its file and labels sidecar: the first unit of a
    report a remote worker (viewer/cluster.py) runs on its own."""
    with Run(path) as run:
        return histograms(RunData.of(name, run))


def run_report(name: str, path: str, profile: Histograms) -> RunHealth:
    """One run's report against `profile` (the others' histograms): the second unit."""
    with Run(path) as run:
        return run_health(RunData.of(name, run), profile)


def leave_one_out(own: Sequence[Histograms]) -> list[Histograms]:
    """For each run, the profile of all the other runs: the total minus its own share."""
    total: Histograms = {}
    for h in own:
        total = add(total, h)
    return [add(total, h, -1.0) for h in own]


def report(runs: Sequence[RunData]) -> list[RunHealth]:
    """The health of every run, each judged against the speed profiles of the others."""
    own = [histograms(d) for d in runs]
    return [run_health(d, p) for d, p in zip(runs, leave_one_out(own), strict=True)]


def mode_totals(reports: Sequence[RunHealth]) -> list[ModeHealth]:
    """Per behavioral mode over a workspace: the runs' ModeHealth summed by name."""
    acc: dict[str, list[float]] = {}
    for r in reports:
        for m in r.modes:
            a = acc.setdefault(m.mode, [0.0, 0, 0.0, 0])
            a[0] += m.seconds
            a[1] += m.usable_moments
            a[2] += m.correction_seconds
            a[3] += m.findings
    return [ModeHealth(k, v[0], int(v[1]), v[2], int(v[3])) for k, v in acc.items()]


def finding_counts(reports: Sequence[RunHealth]) -> Mapping[str, int]:
    """How many findings of each kind over the workspace."""
    out: dict[str, int] = {}
    for r in reports:
        for f in r.findings:
            out[f.kind] = out.get(f.kind, 0) + 1
    return out


def thresholds() -> dict[str, float]:
    """The named thresholds, as a report shows them beside its findings."""
    return {
        "still_seconds": STILL_SECONDS, "still_speed": STILL_SPEED, "still_motor": STILL_MOTOR,
        "jerk_window_s": JERK_WINDOW_S, "jerk_limit": JERK_LIMIT,
        "flicker_seconds": FLICKER_SECONDS, "lead_min_seconds": LEAD_MIN_SECONDS,
        "speed_window_s": SPEED_WINDOW_S, "speed_min_seconds": SPEED_MIN_SECONDS,
        "speed_tail": SPEED_TAIL, "speed_margin": SPEED_MARGIN,
    }
