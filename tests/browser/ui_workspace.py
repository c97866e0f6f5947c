"""A small real workspace for the browser tests: run files written by the real RunWriter, with
frames that look like a path through grass (so screenshots show something a person recognises),
and checkpoints of real networks.

Kept apart from conftest.py so `python tests/browser/ui_workspace.py DIR` makes the same workspace
for trying the page by hand.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from multinet.runs import RunWriter

HEIGHT, WIDTH = 94, 168
MODES = ("direct", "follow", "furtive")
SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"


def copy_sample_frames(source: Path, out: Path, n: int, start: int = 0, *,
                       modes_in_thirds: bool = False, speed: bool = False) -> Path:
    """n frames of a sample run from `start` (real images and car), written by the real writer:
    their own modes, or direct / follow / furtive in thirds; with `speed`, their `/sim/speed`."""
    from multinet.runs import Run

    with Run(source) as run, RunWriter(out, encoding="jpeg", source="test") as w:
        w.set_attrs(**{k: run.attrs[k] for k in ("car", "camera") if k in run.attrs})
        for k in range(n):
            i = start + k
            mode = k * 3 // n if modes_in_thirds else int(run.behavioral[i])
            w.append(run.frame(i, "left"), run.frame(i, "right"),
                     timestamp=float(run.timestamps[k]), steer=float(run.steer[i]),
                     motor=float(run.motor[i]), behavioral=mode)
        if speed:
            w.add_dataset("sim/speed", run.dataset("sim/speed")[start:start + n],
                          {"units": "m/s"})
    return out


def scene(offset: float, shade: float, lead: bool, stereo: int = 0) -> np.ndarray:
    """A (94, 168, 3) frame: sky, grass, a grey path whose centre is `offset` (-1..1) away."""
    img = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    horizon = 36
    sky = np.linspace(200, 150, horizon)[:, None]
    img[:horizon, :, 0] = (sky * 0.75).astype(np.uint8)
    img[:horizon, :, 1] = (sky * 0.85).astype(np.uint8)
    img[:horizon, :, 2] = sky.astype(np.uint8)
    rows = np.arange(horizon, HEIGHT)
    depth = (rows - horizon + 1) / (HEIGHT - horizon)  # 0 far .. 1 near
    img[horizon:, :, 0] = (60 * shade)
    img[horizon:, :, 1] = (110 + 40 * depth[:, None] * shade).astype(np.uint8)
    img[horizon:, :, 2] = 50
    cols = np.arange(WIDTH)[None, :]
    centre = WIDTH / 2 + stereo + offset * 60 * (1 - depth[:, None]) * 0.9
    half = 6 + 50 * depth[:, None]
    path = np.abs(cols - centre) < half
    ground = img[horizon:]
    ground[path] = (np.array([150, 150, 145]) * shade).astype(np.uint8)
    if lead:  # a lead car ahead, for the follow mode
        y0, x0 = horizon + 8, int(WIDTH / 2 + stereo + offset * 40) - 8
        img[y0:y0 + 10, max(x0, 0):x0 + 16] = (200, 40, 40)
    return img


def write_run(path: Path, n: int, *, autonomous: bool, seed: int) -> Path:
    """A run of n frames at 30 Hz: direct, follow, furtive in thirds; with `autonomous`, the
    network drives and a human corrects it twice."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    behavioral = np.repeat([0, 1, 2], -(-n // 3))[:n]
    operation = np.zeros(n, int)
    if autonomous:
        operation[:] = 1
        operation[n // 5 : n // 5 + 20] = 2
        operation[2 * n // 3 : 2 * n // 3 + 12] = 2
    steer = 0.5 + 0.25 * np.sin(t / 25 + seed) + 0.02 * rng.standard_normal(n)
    motor = np.where(behavioral == 2, 0.56, 0.64) + 0.02 * np.sin(t / 9)
    offset = np.cumsum(steer - 0.5) / 20
    offset = np.clip(offset - offset.mean(), -1, 1)
    with RunWriter(path, encoding="jpeg", height=HEIGHT, width=WIDTH, source="test") as w:
        for i in range(n):
            shade = 0.85 + 0.15 * np.sin(i / 40)
            lead = behavioral[i] == 1
            w.append(
                scene(offset[i], shade, lead), scene(offset[i], shade, lead, stereo=-4),
                timestamp=i / 30.0, steer=float(np.clip(steer[i], 0, 1)),
                motor=float(motor[i]), behavioral=int(behavioral[i]),
                operation=int(operation[i]),
            )
    return path


def write_models(folder: Path) -> list[str]:
    """Real checkpoints of seeded, untrained networks: one MultiNet, one MTL group."""
    import torch

    from multinet.checkpoints import save_checkpoint
    from multinet.nets import NetConfig, build_net

    folder.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    net = build_net(NetConfig(kind="multinet"))
    save_checkpoint(folder / "multinet_s0.safetensors", net,
                    {"kind": "multinet", "modes": list(MODES), "epoch": 1,
                     "metrics": {"val_loss": 0.05}})
    for mode in MODES:
        net = build_net(NetConfig(kind="mtl"))
        save_checkpoint(folder / f"mtl_s0-{mode}.safetensors", net,
                        {"kind": "mtl", "group": "mtl_s0", "mode": mode, "modes": list(MODES),
                         "epoch": 1, "metrics": {"val_loss": 0.06}})
    return ["multinet_s0", "mtl_s0"]


def make_workspace(root: Path) -> Path:
    for sub in ("runs", "models", "results", "recordings"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    write_run(root / "runs" / "sidewalk_000.h5", 360, autonomous=True, seed=0)
    write_run(root / "runs" / "sidewalk_001.h5", 240, autonomous=False, seed=1)
    write_models(root / "models")
    return root


if __name__ == "__main__":
    print(make_workspace(Path(sys.argv[1])))
