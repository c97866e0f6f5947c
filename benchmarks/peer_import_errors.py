"""The error of every peer fixture's import with default flags (issue 26's measure).

    python benchmarks/peer_import_errors.py

Imports each recording of tests/fixtures/ (written by DonkeyCar's, rosbags', the mcap
libraries' and lerobot's own writers) with no flags at all, and prints per run: frames, the
largest steer, motor and time error against the values the generators wrote
(tests/fixtures/make_fixtures/*_spec.py), and whether the modes match; or the one line the
import is refused with. The expected values are the tests' own formulas.
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(FIXTURES / "make_fixtures"))

import lerobot_spec as ls  # noqa: E402
import recording_spec as rs  # noqa: E402

from multinet.importers import plan_donkeycar, plan_rosbag  # noqa: E402
from multinet.importers.common import SourceError  # noqa: E402
from multinet.importers.lerobot import plan_lerobot  # noqa: E402
from multinet.runs import Run  # noqa: E402

Expected = Callable[[Run, int], tuple[np.ndarray, np.ndarray, np.ndarray]]  # steer, motor, t


def _driven(values: dict) -> tuple[float, float]:
    mode = values["user/mode"]
    angle = values["pilot/angle"] if mode != "user" and values.get("pilot/angle") is not None \
        else values["user/angle"]
    throttle = values["pilot/throttle"] if mode == "local" else values["user/throttle"]
    return angle, throttle


def _tub_v2(run: Run, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    kept = [i for i in rs.TUB_V2_SESSIONS[k] if i not in rs.TUB_V2_DELETED]
    d = np.array([_driven(rs.tub_v2_record(i)) for i in kept])
    return (d[:, 0] + 1) / 2, (d[:, 1] + 1) / 2, np.array([rs.tub_v2_time(i) for i in kept])


def _bag(key: str, motor: tuple[float, float]) -> Expected:
    def expected(run: Run, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, hz = getattr(rs, f"{key}_FRAMES"), getattr(rs, f"{key}_HZ")
        t = np.arange(n) / hz
        dur = n / hz
        return (np.array([(rs.triangle(x, dur) + 1) / 2 for x in t]),
                np.array([(rs.ramp(x, dur, *motor) + 1) / 2 for x in t]), t + rs.T0)
    return expected


def _mcap(key: str, motor: tuple[float, float] | None) -> Expected:
    def expected(run: Run, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, hz = getattr(rs, f"MCAP_{key}_FRAMES"), getattr(rs, f"MCAP_{key}_HZ")
        t, dur = np.arange(n) / hz, n / hz
        st = np.array(rs.mcap_signal_times(n, hz))

        def on(f: Callable[[float], float]) -> np.ndarray:
            return np.interp(t, st, [(f(x) + 1) / 2 for x in st])
        m = on(lambda x: rs.ramp(x, dur, *motor)) if motor else np.asarray(run.motor)
        return on(lambda x: rs.triangle(x, dur)), m, t + rs.T0
    return expected


def _lerobot(run: Run, e: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(run)
    a = np.array([ls.angle(e, i) for i in range(n)], np.float32).astype(np.float64)
    th = np.array([ls.throttle(e, i) for i in range(n)], np.float32).astype(np.float64)
    return (a + 1) / 2, (th + 1) / 2, np.arange(n) / ls.FPS


def _plans(kind: str, path: Path, runs: Path) -> list:
    if kind == "donkeycar":
        return plan_donkeycar(path, runs)
    if kind == "lerobot":
        return plan_lerobot(path, runs)
    return [plan_rosbag(path, runs)]


CASES: list[tuple[str, str, Expected | None]] = [
    ("tub_v2", "donkeycar", _tub_v2),
    ("tub_v1", "donkeycar", None),  # v1's values: the tests compare them record by record
    ("car_ros1.bag", "rosbag", _bag("ROS1", (0.0, 0.6))),
    ("car_ros2_mcap", "rosbag", _bag("ROS2_MCAP", (-0.2, 0.5))),
    ("car_ros2_sqlite", "rosbag", _bag("ROS2_SQLITE", (0.0, 0.4))),
    ("car_ros2.mcap", "rosbag", _mcap("ROS2", (0.0, 0.5))),
    ("car_ros1.mcap", "rosbag", _mcap("ROS1", None)),
    ("lerobot_v30_video", "lerobot", _lerobot),
    ("lerobot_v30_images", "lerobot", _lerobot),
    ("lerobot_v21", "lerobot", _lerobot),
]


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        for name, kind, expected in CASES:
            runs = Path(d) / name / "runs"
            try:
                plans = _plans(kind, FIXTURES / name, runs)
            except SourceError as e:
                print(f"{name:<20} refused: {e}")
                continue
            for k, plan in enumerate(plans):
                path = plan.write(None).path
                with Run(path) as run:
                    line = f"{name:<20} {path.stem:<28} {len(run):4d} frames"
                    if expected is not None:
                        s, m, t = expected(run, k)
                        line += (f"  steer {np.abs(run.steer - s).max():.1e}"
                                 f"  motor {np.abs(run.motor - m).max():.1e}"
                                 f"  time {np.abs(run.timestamps - t).max():.1e} s")
                    else:
                        lo, hi = float(run.steer.min()), float(run.steer.max())
                        line += f"  steer {lo:.3f}..{hi:.3f} (compared in the tests)"
                print(line)


if __name__ == "__main__":
    main()
