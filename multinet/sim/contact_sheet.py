"""A contact sheet of the simulator: every behavioral mode under every condition, on a trail
world and a sidewalk world, so a person can check at a glance that the path is recognisable.

    python -m multinet.sim.contact_sheet docs/contact_sheet.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from multinet.modes import BEHAVIORAL_NAMES, BehavioralMode
from multinet.sim.drive import simulate
from multinet.sim.render import Renderer
from multinet.sim.world import World

CONDITIONS = ("day", "evening", "night", "day-wet", "evening-mud")
WORLD_SEEDS = (0, 1)  # a trail world and a sidewalk world
SECONDS = 9.0  # how far into each drive the frame is taken
SCALE = 2


def frames(seed: int, condition: str) -> list[np.ndarray]:
    """The left image of each mode's drive, SECONDS in, in one world and condition."""
    world = World.generate(seed, condition)
    renderer = Renderer(world)
    out = []
    for mode in BehavioralMode:
        trace = simulate(world, mode, seconds=SECONDS, seed=seed, start_s=25.0)
        lead = trace.lead[-1]
        lead_pose = None if np.isnan(lead[0]) else (*lead, 0.0)
        out.append(renderer.render(trace.pose[-1], lead_pose)[0])
    return out


def make_contact_sheet(path: str | Path) -> Path:
    """Write the sheet (rows: conditions; columns: modes in each world) as a PNG."""
    rows, surfaces = [], []
    for condition in CONDITIONS:
        row = []
        for seed in WORLD_SEEDS:
            row += frames(seed, condition)
        rows.append(np.concatenate(row, axis=1))
    surfaces = [World.generate(s).surface for s in WORLD_SEEDS]
    sheet = np.concatenate(rows, axis=0)
    h, w = sheet.shape[:2]
    img = Image.fromarray(sheet).resize((w * SCALE, h * SCALE), Image.NEAREST)
    left_margin, top_margin = 110, 24
    canvas = Image.new("RGB", (img.width + left_margin, img.height + top_margin), "white")
    canvas.paste(img, (left_margin, top_margin))
    draw = ImageDraw.Draw(canvas)
    cell_w, cell_h = 168 * SCALE, 94 * SCALE
    for i, (seed, surface) in enumerate(zip(WORLD_SEEDS, surfaces, strict=True)):
        for j, name in enumerate(BEHAVIORAL_NAMES):
            x = left_margin + (i * len(BEHAVIORAL_NAMES) + j) * cell_w + 6
            draw.text((x, 6), f"{name}  (world {seed}, {surface})", fill="black")
    for k, condition in enumerate(CONDITIONS):
        draw.text((6, top_margin + k * cell_h + cell_h // 2), condition, fill="black")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(path)
    return path


if __name__ == "__main__":
    print(make_contact_sheet(sys.argv[1] if len(sys.argv) > 1 else "docs/contact_sheet.png"))
