"""Drive a car with an exported MultiNet: the loop that runs on the car, without multinet-view.

Each tick (30 Hz) the loop takes the stereo pair from the cameras, keeps the previous pair,
stacks the four frames [L(t-1), R(t-1), L(t), R(t)] as the network's 12x94x168 input, adds the
behavioral mode the driver chose (direct, follow or furtive, by its index in the file's own
mode list), runs the exported file, and actuates the 10th steer and the 10th motor value (the
furthest prediction, as the paper's car did).

Needs only numpy and one runtime: onnxruntime for a .onnx file, torch for a TorchScript file
(`multinet-view export-model CKPT --format onnx|torchscript --out FILE` makes either). To try
it on a desk, `--frames-from RUN.h5` replays a recorded run's frames as the camera (needs h5py,
and simplejpeg or Pillow for JPEG runs) and prints the commands instead of actuating them:

    python examples/car_loop.py driver.onnx --frames-from sample_data/runs/x.h5 --mode follow
"""

from __future__ import annotations

import argparse
import io
import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

FRAME_SHAPE = (94, 168, 3)  # H, W, RGB: what the network was trained on
STEER_10, MOTOR_10 = 9, 19  # the actuated outputs: 10th steer, 10th motor
STOP = 0.5  # motor 0.5 = stand still; steer 0.5 = straight


class Driver:
    """An exported driver file: frames and a mode in, (steer, motor) out."""

    def __init__(self, path: Path) -> None:
        data = path.read_bytes()
        if data[:2] == b"PK":  # TorchScript archives are zip files
            import torch

            extra = {"multinet.json": ""}
            module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
            self.meta = json.loads(extra["multinet.json"])
            self._run = lambda x, m: module(torch.from_numpy(x), torch.from_numpy(m)).numpy()
        else:
            import onnxruntime as ort

            session = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
            self.meta = json.loads(session.get_modelmeta().custom_metadata_map["multinet"])
            self._run = lambda x, m: session.run(None, {"images": x, "mode": m})[0]
        self.modes: list[str] = self.meta["modes"]

    def mode_index(self, name: str) -> int:
        if name not in self.modes:
            raise SystemExit(f"mode {name!r} is not one of this driver's modes {self.modes}")
        return self.modes.index(name)

    def __call__(self, frames: list[np.ndarray], mode: int) -> tuple[float, float]:
        """frames: [L(t-1), R(t-1), L(t), R(t)], each (94, 168, 3) uint8 -> steer, motor."""
        x = to_input(frames)  # (1, 12, 94, 168) float32
        out = self._run(x, np.array([mode], dtype=np.int64))  # (1, 20)
        return float(np.clip(out[0, STEER_10], 0, 1)), float(np.clip(out[0, MOTOR_10], 0, 1))


def to_input(frames: list[np.ndarray]) -> np.ndarray:
    """Four HxWx3 uint8 frames -> (1, 12, 94, 168) float32 x / 255 - 0.5, channels first."""
    for f in frames:
        if f.shape != FRAME_SHAPE:
            raise ValueError(f"frames must be {FRAME_SHAPE} uint8 (resize on the camera side), "
                             f"got {f.shape}")
    stack = np.concatenate(frames, axis=2)  # (94, 168, 12)
    return (stack.transpose(2, 0, 1)[None].astype(np.float32) / 255.0 - 0.5).astype(np.float32)


def replay_camera(run_path: Path) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """A stand-in for the stereo camera: the (left, right) frames of a recorded run file."""
    import h5py

    with h5py.File(run_path, "r") as f:
        jpeg = f["camera"].attrs.get("encoding", "raw") == "jpeg"
        n = len(f["camera/timestamp"])
        for i in range(n):
            pair = []
            for cam in ("left", "right"):
                if jpeg:
                    off = f[f"camera/{cam}_offsets"]
                    pair.append(_decode(f[f"camera/{cam}"][off[i] : off[i + 1]].tobytes()))
                else:
                    pair.append(f[f"camera/{cam}"][i])
            yield pair[0], pair[1]


def _decode(data: bytes) -> np.ndarray:
    try:
        import simplejpeg

        return simplejpeg.decode_jpeg(data)
    except ImportError:
        from PIL import Image

        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def actuate(step: int, steer: float, motor: float, ms: float) -> None:
    """On a car: write to the steering servo and the motor controller. Here: print."""
    print(f"step {step:5d}  steer {steer:.3f}  motor {motor:.3f}  ({ms:.1f} ms)", flush=True)


def main() -> None:
    """Drive a car with an exported MultiNet."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("driver", type=Path, help="an exported .onnx or TorchScript .pt file")
    p.add_argument("--frames-from", type=Path, required=True,
                   help="a run file (.h5) to replay as the camera")
    p.add_argument("--mode", default="direct", help="behavioral mode (default direct)")
    p.add_argument("--steps", type=int, default=0, help="stop after this many ticks (0: all)")
    p.add_argument("--realtime", action="store_true", help="tick at 30 Hz, not as fast as can")
    args = p.parse_args()
    driver = Driver(args.driver)
    mode = driver.mode_index(args.mode)
    period = 1.0 / float(driver.meta.get("frame_rate", 30.0))
    previous: tuple[np.ndarray, np.ndarray] | None = None
    try:
        for step, (left, right) in enumerate(replay_camera(args.frames_from)):
            if args.steps and step >= args.steps:
                break
            tick = time.perf_counter()
            lp, rp = previous if previous is not None else (left, right)  # first tick: no t-1
            steer, motor = driver([lp, rp, left, right], mode)
            actuate(step, steer, motor, (time.perf_counter() - tick) * 1e3)
            previous = (left, right)
            if args.realtime:
                time.sleep(max(0.0, period - (time.perf_counter() - tick)))
    finally:
        print(f"stop: steer 0.500  motor {STOP:.3f}")  # a car: stop the motor whatever happened


if __name__ == "__main__":
    main()
