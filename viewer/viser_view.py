"""The 3D scene of a run in viser: the world, the car at the selected moment, and its paths.

`show_run` draws what does not change over a run: the ground, the path surface and its edges,
shrubs and obstacles (from the `world/*` datasets a simulated run stores; flat ground when a run
has none) and the whole driven trajectory. `show_moment` puts the car where it was at a frame and
draws, from there, the ground-truth future path and each model's predicted path, all through the
one kinematic bicycle of `multinet.trajectory` (batched in `viewer.paths`), so the 3D paths are
the same as those Rerun projects into the camera images.

World frame: x east, y north, z up, metres. The car's pose comes from `sim/pose` (x, y, yaw per
frame); a recorded run without it is dead-reckoned from its steer and motor.
The server binds `host` (127.0.0.1 by default) and serves viser's own client files, which ship
inside the viser wheel, so the page works offline.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser

from multinet.predict import split_prediction
from multinet.runs import Run
from multinet.trajectory import (
    RunGeometry,
    dead_reckon,
    future_controls,
    predict_paths,
    run_geometry,
    to_world,
)
from viewer.paths import GT_COLOR, STRIDE, series_color
from viewer.rerun_view import PortInUseError, pick_port

GROUND_COLOR = (120, 150, 95)
PATH_COLOR = (185, 180, 170)
EDGE_COLOR = (90, 90, 90)
SHRUB_COLOR = (50, 120, 50)
OBSTACLE_COLORS = {0: (255, 120, 0), 1: (150, 110, 70)}  # cone, box (multinet.sim.world)
CAR_COLOR = (200, 40, 40)
LEAD_COLOR = (60, 60, 200)
TRACE_COLOR = (255, 255, 255)
LINE_Z = 0.03  # paths float this far above the ground, so the path surface does not hide them
PATH_THICKNESS = 0.04  # metres
CAR_HEIGHT = 0.15  # metres; length and width come from the run's car parameters


class ViserViewError(RuntimeError):
    """The 3D scene could not do what was asked; the message says why."""


@dataclass
class _RunState:
    path: Path
    poses: np.ndarray  # (N, 3) x, y, yaw
    lead: np.ndarray | None  # (N, 2) or None
    steer: np.ndarray  # (N, 10) recorded future steer per frame
    motor: np.ndarray  # (N, 10)
    geometry: RunGeometry
    predictions: dict[str, np.ndarray]


def _segments(xy: np.ndarray, z: float = LINE_Z, closed: bool = False) -> np.ndarray:
    """A polyline (P, 2) as line segments (P - 1, 2, 3) for add_line_segments."""
    pts = np.column_stack([xy, np.full(len(xy), z)])
    if closed:
        pts = np.vstack([pts, pts[:1]])
    return np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))  # wxyz about +z


def _unit_sphere(rings: int = 6, sectors: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """A low-poly sphere of radius 1: vertices (V, 3), faces (F, 3)."""
    theta = np.linspace(0, math.pi, rings + 1)[:, None]
    phi = np.linspace(0, 2 * math.pi, sectors, endpoint=False)[None, :]
    v = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                  np.cos(theta) * np.ones_like(phi)], axis=-1).reshape(-1, 3)
    faces = []
    for r in range(rings):
        for k in range(sectors):
            a, b = r * sectors + k, r * sectors + (k + 1) % sectors
            faces += [(a, a + sectors, b), (b, a + sectors, b + sectors)]
    return v.astype(np.float32), np.array(faces, dtype=np.uint32)


def _unit_cone(sectors: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A cone of base radius 1 and height 1 standing on z = 0."""
    phi = np.linspace(0, 2 * math.pi, sectors, endpoint=False)
    ring = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(sectors)])
    v = np.vstack([ring, [[0, 0, 1], [0, 0, 0]]]).astype(np.float32)
    tip, base = sectors, sectors + 1
    faces = [(k, (k + 1) % sectors, tip) for k in range(sectors)]
    faces += [((k + 1) % sectors, k, base) for k in range(sectors)]
    return v, np.array(faces, dtype=np.uint32)


def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    """A cube of side 1 standing on z = 0, centred on x and y."""
    v = np.array([[x, y, z] for z in (0, 1) for y in (-0.5, 0.5) for x in (-0.5, 0.5)],
                 dtype=np.float32)
    faces = [(0, 2, 1), (1, 2, 3), (4, 5, 6), (5, 7, 6), (0, 1, 4), (1, 5, 4),
             (2, 6, 3), (3, 6, 7), (0, 4, 2), (2, 4, 6), (1, 3, 5), (3, 7, 5)]
    return v, np.array(faces, dtype=np.uint32)


def path_surface(centerline: np.ndarray, half_width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The path as a triangle mesh: vertices (2M, 3) left and right edges, faces (2M, 3).

    The centreline of a simulated world is a closed loop; it is closed here too when its ends
    meet (within two sample spacings), otherwise left open.
    """
    c = np.asarray(centerline, dtype=np.float64)
    m = len(c)
    step = np.median(np.linalg.norm(np.diff(c, axis=0), axis=1)) if m > 1 else 0.0
    closed = m > 2 and np.linalg.norm(c[0] - c[-1]) < 2 * step
    d = np.gradient(c, axis=0)
    if closed:
        d = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    t = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    n = np.column_stack([-t[:, 1], t[:, 0]])  # left normal
    hw = np.asarray(half_width, dtype=np.float64)[:, None]
    left, right = c + n * hw, c - n * hw
    v = np.vstack([np.column_stack([left, np.full(m, 0.005)]),
                   np.column_stack([right, np.full(m, 0.005)])]).astype(np.float32)
    last = m if closed else m - 1
    i = np.arange(last)
    j = (i + 1) % m
    faces = np.concatenate([np.stack([i, m + i, j], 1), np.stack([j, m + i, m + j], 1)])
    return v, faces.astype(np.uint32)


class ViserScene:
    """A viser server in this process, on `host` only, showing one run and one moment."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.host, self.port = host, port
        self.server: viser.ViserServer | None = None
        self.frame: int | None = None
        self._run: _RunState | None = None
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        if self.server is None:
            raise ViserViewError("the 3D scene is not started; call start() first")
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.server.get_port()}"

    def start(self) -> None:
        """Start serving; an explicit port that is taken raises PortInUseError."""
        with self._lock:
            if self.server is not None:
                return
            if self.port:  # viser would quietly move to the next port; say so instead
                pick_port(self.host, self.port, "viser")
            self.server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
            self.server.scene.set_up_direction("+z")
            self._draw_ground(np.array([[-10.0, -10.0], [10.0, 10.0]]))

    def stop(self) -> None:
        with self._lock:
            if self.server is not None:
                self.server.stop()
                self.server = None

    def __enter__(self) -> ViserScene:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _scene(self) -> viser.SceneApi:
        if self.server is None:
            raise ViserViewError("the 3D scene is not started; call start() first")
        return self.server.scene

    # ------------------------------------------------------------------------------ the run

    def show_run(self, run_path: Path, *, predictions: Mapping[str, np.ndarray] | None = None,
                 stride: int = STRIDE) -> None:
        """Draw a run's world and trajectory; `predictions` (N, 20) per model are kept for
        `show_moment` calls that give none."""
        with Run(run_path) as run:
            geometry = run_geometry(run, stride)
            steer, motor = future_controls(run.steer, run.motor, stride)  # (N, 10) each
            pose = run.dataset("sim/pose")
            poses = (np.asarray(pose, dtype=np.float64)[:, :3] if pose is not None
                     else dead_reckon(run.steer, run.motor, geometry))
            lead = run.dataset("sim/lead")
            world = {k: run.dataset(f"world/{k}") for k in
                     ("centerline", "half_width", "shrubs", "shrub_height", "obstacles")}
            state = _RunState(Path(run_path), poses, lead, steer, motor, geometry,
                              {k: np.asarray(v, dtype=np.float64)
                               for k, v in (predictions or {}).items()})
        with self._lock:
            scene = self._scene()
            scene.reset()
            scene.set_up_direction("+z")
            self._draw_world(world, poses)
            scene.add_line_segments("/run/trace", _segments(poses[:, :2], z=0.01),
                                    TRACE_COLOR, thickness=0.02)
            self._run, self.frame = state, None
        self.show_moment(0)

    def _draw_ground(self, bounds: np.ndarray) -> None:
        lo, hi = bounds
        size = float(max(hi - lo) + 10.0)
        centre = (lo + hi) / 2
        self._scene().add_grid("/world/ground", width=size, height=size, cell_size=1.0,
                               section_size=10.0, plane_color=GROUND_COLOR, plane_opacity=1.0,
                               position=(float(centre[0]), float(centre[1]), 0.0))

    def _draw_world(self, world: dict[str, np.ndarray | None], poses: np.ndarray) -> None:
        scene = self._scene()
        c, hw = world["centerline"], world["half_width"]
        points = poses[:, :2] if c is None else np.vstack([c, poses[:, :2]])
        self._draw_ground(np.array([points.min(axis=0), points.max(axis=0)]))
        if c is not None and len(c) > 1:
            hw = np.full(len(c), 1.0) if hw is None or len(hw) != len(c) else hw
            v, f = path_surface(c, hw)
            scene.add_mesh_simple("/world/path", v, f, color=PATH_COLOR, side="double")
            m = len(c)
            for side, edge in (("left", v[:m, :2]), ("right", v[m:, :2])):
                scene.add_line_segments(f"/world/edge_{side}", _segments(edge, z=0.01),
                                        EDGE_COLOR, thickness=0.03)
        shrubs = world["shrubs"]
        if shrubs is not None and len(shrubs):
            h = world["shrub_height"]
            h = shrubs[:, 2] * 1.5 if h is None or len(h) != len(shrubs) else h
            v, f = _unit_sphere()
            scales = np.column_stack([shrubs[:, 2], shrubs[:, 2], h / 2]).astype(np.float32)
            pos = np.column_stack([shrubs[:, :2], h / 2]).astype(np.float32)
            scene.add_batched_meshes_simple(
                "/world/shrubs", v, f, batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(pos), 1)),
                batched_positions=pos, batched_scales=scales, batched_colors=SHRUB_COLOR)
        obstacles = world["obstacles"]
        if obstacles is not None and len(obstacles):
            for kind, (v, f) in ((0, _unit_cone()), (1, _unit_box())):
                sel = obstacles[obstacles[:, 3].astype(int) == kind]
                if len(sel):
                    size = sel[:, 2].astype(np.float32)
                    scene.add_batched_meshes_simple(
                        f"/world/obstacles_{kind}", v, f,
                        batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(sel), 1)),
                        batched_positions=np.column_stack([sel[:, :2], np.zeros(len(sel))]),
                        batched_scales=np.column_stack([size / 2, size / 2, size]),
                        batched_colors=OBSTACLE_COLORS[kind])

    # --------------------------------------------------------------------------- the moment

    def show_moment(self, frame: int,
                    predictions: Mapping[str, np.ndarray] | None = None) -> None:
        """The car at `frame`, its ground-truth future path and each model's predicted path.

        `predictions` maps model name -> that moment's (20,) outputs (or a run's (N, 20), of
        which row `frame` is used); None uses those given to `show_run`. A NaN row draws no
        path for that model. The camera of every open page moves with the car, keeping its
        angle and distance, so the page follows the moment the web UI selects.
        """
        with self._lock:
            run = self._run
            if run is None:
                raise ViserViewError("no run is shown; call show_run(run) before show_moment")
            n = len(run.poses)
            if not 0 <= frame < n:
                raise IndexError(f"frame {frame} out of range for a run of {n} frames")
            pose = run.poses[frame]
            rows = self._moment_rows(run, frame, predictions)
            scene = self._scene()
            self._draw_car(run, frame, pose)
            gt = predict_paths(run.steer[frame][None], run.motor[frame][None],
                               car=run.geometry.car, dt=run.geometry.dt)[0]  # (11, 2)
            scene.add_line_segments("/moment/ground_truth", _segments(to_world(gt, pose)),
                                    GT_COLOR, thickness=PATH_THICKNESS)
            for i, (name, row) in enumerate(rows.items()):
                node = f"/moment/predicted/{i}"
                if not np.isfinite(row).all():
                    if node in _names(scene):
                        scene.remove_by_name(node)
                    continue
                steer, motor = split_prediction(row[None])  # (1, 10) each
                path = predict_paths(steer, motor, car=run.geometry.car, dt=run.geometry.dt)[0]
                scene.add_line_segments(node, _segments(to_world(path, pose), z=LINE_Z + 0.005),
                                        series_color(i), thickness=PATH_THICKNESS)
                scene.add_label(f"{node}/label", name, position=(
                    *to_world(path[-1], pose), 0.15))
            for stale in range(len(rows), 16):
                if f"/moment/predicted/{stale}" in _names(scene):
                    scene.remove_by_name(f"/moment/predicted/{stale}")
            self._follow(pose, None if self.frame is None else run.poses[self.frame])
            self.frame = frame

    def _moment_rows(self, run: _RunState, frame: int,
                     predictions: Mapping[str, np.ndarray] | None) -> dict[str, np.ndarray]:
        source = run.predictions if predictions is None else predictions
        rows: dict[str, np.ndarray] = {}
        for name, value in source.items():
            arr = np.asarray(value, dtype=np.float64)
            row = arr[frame] if arr.ndim == 2 else arr
            if row.shape != (20,):
                raise ValueError(f"{name!r}: a prediction is (20,) or (N, 20), got {arr.shape}")
            rows[name] = row
        return rows

    def _draw_car(self, run: _RunState, frame: int, pose: np.ndarray) -> None:
        scene, car = self._scene(), run.geometry.car
        scene.add_box("/moment/car", color=CAR_COLOR,
                      dimensions=(car.length_m, car.width_m, CAR_HEIGHT),
                      position=(float(pose[0]), float(pose[1]), CAR_HEIGHT / 2),
                      wxyz=_yaw_quat(float(pose[2])))
        if run.lead is not None and frame < len(run.lead) and np.isfinite(run.lead[frame]).all():
            lx, ly = (float(v) for v in run.lead[frame][:2])
            scene.add_box("/moment/lead", color=LEAD_COLOR,
                          dimensions=(car.length_m, car.width_m, CAR_HEIGHT),
                          position=(lx, ly, CAR_HEIGHT / 2))
        elif "/moment/lead" in _names(scene):
            scene.remove_by_name("/moment/lead")

    def _follow(self, pose: np.ndarray, previous: np.ndarray | None) -> None:
        """Move every client's camera with the car (first moment: look at it from behind)."""
        assert self.server is not None  # checked by the callers' _scene()
        target = np.array([pose[0], pose[1], 0.0])
        behind = target + np.array([-4 * math.cos(pose[2]), -4 * math.sin(pose[2]), 3.0])
        self.server.initial_camera.position = tuple(behind)
        self.server.initial_camera.look_at = tuple(target)
        for client in self.server.get_clients().values():
            with client.atomic():
                if previous is None:
                    client.camera.position, client.camera.look_at = behind, target
                else:
                    shift = target - np.array([previous[0], previous[1], 0.0])
                    client.camera.position = client.camera.position + shift
                    client.camera.look_at = client.camera.look_at + shift


def _names(scene: viser.SceneApi) -> set[str]:
    return set(scene._handle_from_node_name)  # noqa: SLF001 - viser has no public listing


__all__ = [
    "PortInUseError",
    "ViserScene",
    "ViserViewError",
    "dead_reckon",
    "path_surface",
    "to_world",
]
