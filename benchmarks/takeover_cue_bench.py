"""Does the disagreement cue come before the safety driver takes over? A scripted live drive.

The sample MultiNet drives the simulated world (multinet.sim.SteppedDrive, the live drive's
stepping) with the simulated safety driver on; the sample MTL is asked about every moment as the
second opinion (multinet.takeover_cue.SecondOpinion), and the cue's rule (TakeoverCue: on while
the disagreement >= threshold) runs beside it. Per route it prints the frame of the safety
driver's first takeover, the frame of the first cue before it, and how far ahead the cue was;
over all routes, how many safety takeovers had a cue in the `--window` seconds before them (the
ones a person following the cue would have pre-empted) and how often the cue was on.

Then one drive applies the cue's takeover rule: a scripted person takes over (brakes: steer 0.5,
motor 0.5, for --hold seconds) whenever the cue comes on, and the drive's TakeoverCue counts the
prompted takeovers, as the live drive's result does; the safety driver's takeovers in that drive
are counted beside them.

    python benchmarks/takeover_cue_bench.py --routes 6 --seconds 40 --threshold 0.002
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "models"


def _policies(first: str, second: str):  # noqa: ANN202
    from multinet.checkpoints import list_models
    from multinet.closed_loop import model_policy
    from multinet.takeover_cue import SecondOpinion

    infos = {i.name: i for i in list_models(SAMPLE)}
    return SecondOpinion(model_policy(infos[first]), model_policy(infos[second]))


def drive(opinion, args: argparse.Namespace, seed: int, *, person_on_cue: bool = False) -> dict:  # noqa: ANN001
    """One route; returns per-frame disagreement, the cue's record and the safety takeovers."""
    from multinet.sim import SteppedDrive, World
    from multinet.sim.drive import PERSON_TOOK_OVER
    from multinet.takeover_cue import TakeoverCue

    world = World.generate(args.world, args.condition)
    sd = SteppedDrive(world, opinion, 0, seed=seed, use_safety=True, predict_always=True)
    cue = TakeoverCue(args.threshold, args.window)
    values, safety, hold = [], [], 0
    for _ in range(round(args.seconds * 30)):
        person = None
        if person_on_cue and (cue.on or hold > 0):
            hold = round(args.hold * 30) if cue.on and hold == 0 else hold - 1
            person = (0.5, 0.5) if hold > 0 else None
        tick = sd.step(person)
        if tick.takeover is not None and tick.takeover != PERSON_TOOK_OVER:
            safety.append(tick.frame)
        values.append(opinion.latest)
        cue.update(tick.frame, opinion.latest, tick.takeover == PERSON_TOOK_OVER)
    return {"values": np.array([np.nan if v is None else v for v in values]), "cue": cue,
            "safety": safety}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--routes", type=int, default=6, help="drives (seeds 0..N-1), direct mode")
    p.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per drive")
    p.add_argument("--threshold", type=float, default=0.002, help="the cue's threshold")
    p.add_argument("--window", type=float, default=2.0, help="seconds: cue -> takeover")
    p.add_argument("--hold", type=float, default=1.0, help="seconds the scripted person holds")
    p.add_argument("--world", type=int, default=0)
    p.add_argument("--condition", default="day")
    p.add_argument("--first", default="multinet-sample")
    p.add_argument("--second", default="mtl-sample")
    args = p.parse_args()
    torch.set_num_threads(1)
    opinion = _policies(args.first, args.second)
    window = round(args.window * 30)
    takeovers, pre_empted, leads, cues, cues_followed, on_frames, frames = 0, 0, [], 0, 0, 0, 0
    all_values, before_takeover = [], []
    t0 = time.perf_counter()
    print(f"{args.first} drives, {args.second} is the second opinion; cue at >= {args.threshold},"
          f" window {args.window} s; {args.routes} routes x {args.seconds} s, direct mode")
    print("route  safety takeovers (frames)   cue onsets  takeovers with a cue <= window before,"
          " lead")
    for seed in range(args.routes):
        d = drive(opinion, args, seed)
        cue, safety, values = d["cue"], d["safety"], d["values"]
        all_values.append(values)
        on = np.nan_to_num(values, nan=0.0) >= args.threshold
        on_frames, frames = on_frames + int(on.sum()), frames + len(on)
        cues += len(cue.onsets)
        cues_followed += sum(any(0 <= s - c <= window for s in safety) for c in cue.onsets)
        hits = []
        for s in safety:
            takeovers += 1
            before_takeover.append(np.nanmax(values[max(0, s - window) : s + 1]))
            recent = [c for c in np.flatnonzero(on[: s + 1]) if s - c <= window]
            if recent:  # the person following the cue would have taken over at its first frame
                lead = (s - int(recent[0])) / 30
                pre_empted += 1
                leads.append(lead)
                hits.append(f"{s}: {lead:.2f} s")
        print(f"{seed:5d}  {str(safety):26}  {len(cue.onsets):10d}  {', '.join(hits) or '-'}")
    v = np.concatenate(all_values)
    v = v[np.isfinite(v)]
    print(f"disagreement over {len(v)} frames: median {np.median(v):.2e}, p90 "
          f"{np.quantile(v, 0.9):.2e}, p99 {np.quantile(v, 0.99):.2e}, max {v.max():.2e}")
    if before_takeover:
        print(f"largest disagreement in the {args.window} s before each safety takeover: median "
              f"{np.median(before_takeover):.2e} (the threshold is {args.threshold:.2e})")
    print(f"cue on {on_frames / max(frames, 1) * 100:.1f} % of frames; {cues} cue onsets, "
          f"{cues_followed} followed by a safety takeover within {args.window} s")
    print(f"safety takeovers {takeovers}; with the cue on in the {args.window} s before: "
          f"{pre_empted}" + (f", the cue ahead by median {np.median(leads):.2f} s (min "
                             f"{min(leads):.2f}, max {max(leads):.2f})" if leads else ""))
    d = drive(opinion, args, 0, person_on_cue=True)
    s = d["cue"].summary()
    print(f"route 0 with the cue's takeover rule applied: {s['cues']} cues, prompted takeovers "
          f"{s['prompted_takeovers']}, unprompted {s['unprompted_takeovers']}, safety "
          f"takeovers {len(d['safety'])} (first at {d['safety'][0] if d['safety'] else None})")
    print(f"wall {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
