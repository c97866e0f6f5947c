"""`multinet-view sample [--out DIR] [--minutes M] [--seed S]`: make a workspace from the simulator.

Expert runs in all three behavioral modes under several conditions, plus one autonomous run
(a deliberately weak policy, corrected by the simulated safety driver). Deterministic: the same
seed and minutes give the same bytes. The committed sample_data/ is made by this command.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from viewer.commands import CommandError

HELP = "make a sample workspace of simulated runs (expert in every mode, one autonomous run)"
AUTONOMOUS_SHARE = 0.14  # of the minutes, for the autonomous run


@dataclass(frozen=True)
class PlannedRun:
    """One run of the sample: who drives, in which mode, world and condition."""

    name: str
    mode: str
    condition: str
    world_offset: int  # added to the seed: the world's seed
    seconds: float
    autonomous: bool = False
    then: str | None = None  # the mode it switches to half way (a person pressing the remote)


# (mode, condition, world offset, mode after half the run): every mode at least twice, every
# condition at least once, two runs that switch mode mid-run as real recordings do
EXPERT_PLAN = (
    ("direct", "day", 0, None),
    ("follow", "day-wet", 1, None),
    ("furtive", "evening", 2, None),
    ("direct", "night", 1, "furtive"),
    ("follow", "evening", 0, "direct"),
    ("furtive", "day-mud", 1, None),
)


def plan(minutes: float) -> list[PlannedRun]:
    """The runs a sample of `minutes` minutes holds, in order."""
    total = minutes * 60.0
    auto = max(5.0, round(total * AUTONOMOUS_SHARE))
    each = (total - auto) / len(EXPERT_PLAN)
    runs = [
        PlannedRun(f"sim-{i + 1:02d}-{mode}{'-then-' + then if then else ''}-{cond}-expert", mode,
                   cond, off, each, then=then)
        for i, (mode, cond, off, then) in enumerate(EXPERT_PLAN)
    ]
    runs.append(
        PlannedRun(
            f"sim-{len(runs) + 1:02d}-direct-day-autonomous",
            "direct",
            "day",
            2,
            auto,
            autonomous=True,
        )
    )
    return runs


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        type=Path,
        default=Path("sample_data"),
        help="workspace folder; runs go to OUT/runs (default: ./sample_data)",
    )
    p.add_argument(
        "--minutes",
        type=float,
        default=3.6,
        help="minutes of driving in all (default 3.6: 3.1 expert, 0.5 autonomous)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of worlds and drives (default 0)")
    p.add_argument(
        "--quality",
        type=int,
        default=60,
        help="JPEG quality of the frames (default 60, keeps the default sample < 40 MB)",
    )
    p.add_argument("--noise", type=float, default=None,
                   help="scale of the experts' noise (default multinet.sim.experts.EXPERT_NOISE, "
                        "0.35; 1.0 is the first simulator's)")
    p.add_argument("--force", action="store_true", help="replace sample runs already in OUT/runs")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multinet.modes import parse_behavioral
    from multinet.sim import NoisyExpertPolicy, World, drive_autonomous, drive_expert
    from multinet.sim.experts import EXPERT_NOISE

    noise = EXPERT_NOISE if args.noise is None else args.noise
    if not 0.0 <= noise <= 5.0:
        raise CommandError(f"--noise must be between 0 and 5, got {noise}")

    if not 0.1 <= args.minutes <= 600:
        raise CommandError(f"--minutes must be between 0.1 and 600, got {args.minutes}")
    if not 1 <= args.quality <= 100:
        raise CommandError(f"--quality must be in 1..100, got {args.quality}")
    folder = args.out / "runs"
    runs = plan(args.minutes)
    taken = [r.name for r in runs if (folder / f"{r.name}.h5").exists()]
    if taken and not args.force:
        raise CommandError(
            f"{folder} already holds {taken[0]}.h5; pass --force to replace, or pick --out"
        )
    folder.mkdir(parents=True, exist_ok=True)
    for i, r in enumerate(tqdm(runs, desc="sample runs", unit="run")):
        world = World.generate(args.seed + r.world_offset, r.condition)
        mode = parse_behavioral(r.mode)
        out = folder / f"{r.name}.h5"
        seed = args.seed * 100 + i
        common = dict(seconds=r.seconds, out_path=out, seed=seed, jpeg_quality=args.quality,
                      overwrite=args.force)
        if r.autonomous:  # the weak policy whose corrections the sample shows
            drive_autonomous(world, NoisyExpertPolicy(drift=0.1, seed=seed), mode, **common)
        else:
            switches = [(r.seconds / 2, parse_behavioral(r.then))] if r.then else []
            drive_expert(world, mode, noise=noise, switches=switches, **common)
    size = sum((folder / f"{r.name}.h5").stat().st_size for r in runs)
    print(f"{len(runs)} runs, {args.minutes:g} minutes of driving, {size / 1e6:.1f} MB in {folder}")
    return 0
