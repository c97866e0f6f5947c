"""The 3D scene of a run in viser: the world, the car at the selected moment, and its paths.

`show_run` draws what does not change over a run: the ground, the path surface and its edges,
shrubs and obstacles (from the `world/*` datasets a simulated run stores; flat ground when a run
has none) and the whole driven trajectory. `show_moment` puts the car where it was at a frame and
draws, from there, the ground-truth future path and each model's predicted path (and, when asked,
one model's path under every behavioral mode, `/moment/counterfactual/<mode>`, in each mode's
colour, the recorded mode's path thicker), all through the one kinematic bicycle of
`multinet.trajectory` (batched in `viewer.paths`), so the 3D paths are the same as those Rerun
projects into the camera images.

A live drive draws through the same functions and node names (`hold`, `show_live_world`,
`show_live_moment`; `viewer.live_views.LiveViser`): live and replay are one view. Colours come
from `viewer.palette`.

World frame: x east, y north, z up, metres. The car's pose comes from `sim/pose` (x, y, yaw per
frame); a recorded run without it is dead-reckoned from its steer and motor.
The server binds `host` (127.0.0.1 by default) and serves viser's own client files, which ship
inside the viser wheel, so the page works offline; its listener answers only loopback Host names
and our own pages' Origins (`viewer.viser_guard`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser

from multinet.predict import split_prediction
from multinet.runs import Run
from multinet.trajectory import (
    CarParams,
    RunGeometry,
    dead_reckon,
    future_controls,
    predict_paths,
    run_geometry,
    to_world,
)
from viewer.palette import GROUND_TRUTH, SCENE, behavioral_color, model_colors, rgb
from viewer.paths import STRIDE
from viewer.rerun_view import PortInUseError, pick_port
from viewer.viser_guard import GuardError, PortGuard, guarding

GROUND_COLOR, PATH_COLOR, EDGE_COLOR = rgb(SCENE["ground"]), rgb(SCENE["path"]), rgb(SCENE["edge"])
SHRUB_COLOR = rgb(SCENE["shrub"])
OBSTACLE_COLORS = {0: rgb(SCENE["cone"]), 1: rgb(SCENE["box"])}  # kinds of multinet.sim.world
CAR_COLOR, LEAD_COLOR, TRACE_COLOR = rgb(SCENE["car"]), rgb(SCENE["lead"]), rgb(SCENE["trace"])
LINE_Z = 0.03  # paths float this far above the ground, so the path surface does not hide them
PATH_THICKNESS = 0.04  # metres
RECORDED_SCALE, COUNTERFACTUAL_SCALE = 1.75, 0.6  # counterfactual paths: the recorded mode's wide
CAR_HEIGHT = 0.15  # metres; length and width come from the run's car parameters
LABEL_Z, LABEL_STEP = 0.15, 0.45  # metres: model labels stack upwards, one step per model
# The chase camera: this far behind the car and this high, looking at a point this far ahead
# and to the right of it. viser's panel sits at the top right of its canvas (and its
# notifications at the top left): looking ahead and to the right puts the car low and left
# of the centre, clear of both, with its predicted paths in the middle of the view.
CHASE_BACK, CHASE_UP, CHASE_AHEAD, CHASE_RIGHT = 3.5, 2.6, 1.8, 0.7


@dataclass(frozen=True)
class Counterfactual:
    """One model's predictions of a run under each of its modes, for every moment's paths."""

    values: np.ndarray  # (N, M, 20)
    modes: tuple[str, ...]  # the model's mode order
    recorded: np.ndarray  # (N,) each frame's recorded (effective) mode name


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
    counterfactual: Counterfactual | None = None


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


class SceneHeld(ViserViewError):
    """A live drive holds the scene; a recorded run is shown again once it ends."""


@dataclass(frozen=True)
class MomentPaths:
    """What a moment shows, in the car's frame at `pose`: the same for replay and live.

    `ground_truth`: the recorded future path (11, 2), None live (the future is not known yet);
    `predicted`: model name -> its predicted path (11, 2); `lead`: the lead car's x, y (world).
    """

    pose: np.ndarray  # (3,) x, y, yaw
    ground_truth: np.ndarray | None = None
    predicted: Mapping[str, np.ndarray] = field(default_factory=dict)
    lead: np.ndarray | None = None
    counterfactual: Mapping[str, np.ndarray] = field(default_factory=dict)  # mode -> (11, 2)
    recorded: str | None = None  # the mode of `counterfactual` the car was in


class ViserScene:
    """A viser server in this process, on `host` only, showing one run and one moment.

    The one scene builder of the 3D view: a recorded run (`show_run`, `show_moment`) and a
    live drive (`hold`, `show_live_world`, `show_live_moment`, `release`) draw the same nodes
    (`/world/*`, `/run/trace`, `/moment/car`, `/moment/lead`, `/moment/ground_truth`,
    `/moment/predicted/<model>`) through the same functions. While a live drive holds the
    scene, a recorded run's `show_*` raises `SceneHeld` instead of pulling the world from under
    the drive; `viewer.viewers` shows the selection again when the drive lets go.

    `origins`: pages besides viser's own that may use it (the API's page); see
    `viewer.viser_guard`: every request to the port is checked in viser's own listener.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0,
                 origins: Iterable[str] = ()) -> None:
        self.host, self.port = host, port
        self.guard = PortGuard.for_server(host, origins)
        self.server: viser.ViserServer | None = None
        self.frame: int | None = None
        self._run: _RunState | None = None
        self._owner: object | None = None  # the live drive holding the scene, if any
        self._car = CarParams()
        self._colors: dict[str, str] = {}
        self._predicted: set[str] = set()  # models with a path drawn
        self._counterfactual: set[str] = set()  # modes with a counterfactual path drawn
        self._pose: np.ndarray | None = None  # where the car was last drawn
        self._placed: set[int] = set()  # clients whose camera follows the car already
        self._lock = threading.RLock()

    @property
    def url(self) -> str:
        if self.server is None:
            raise ViserViewError("the 3D scene is not started; call start() first")
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.server.get_port()}"

    def start(self) -> None:
        """Start serving, guarded; an explicit port that is taken raises PortInUseError."""
        with self._lock:
            if self.server is not None:
                return
            if self.port:  # viser would quietly move to the next port; say so instead
                pick_port(self.host, self.port, "viser")
            try:
                with guarding(self.guard):
                    self.server = viser.ViserServer(host=self.host, port=self.port,
                                                    verbose=False)
            except GuardError as e:
                if self.server is not None:
                    self.server.stop()
                    self.server = None
                raise ViserViewError(str(e)) from None
            self._configure_client()
            self.server.scene.set_up_direction("+z")
            self._draw_ground(np.array([[-10.0, -10.0], [10.0, 10.0]]))

    def _configure_client(self) -> None:
        """The page embeds viser in small panes (a third of 1280 px in the Drive tab): its
        control panel starts minimized so the scene shows, and there is no share button
        (sharing opens a tunnel to viser's servers: nothing leaves the machine)."""
        assert self.server is not None
        self.server.gui.configure_theme(control_width="small", show_share_button=False,
                                        show_logo=False)
        self.server.gui.main_panel.minimize()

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

    # ------------------------------------------------------------------------- who draws

    def hold(self, owner: object) -> None:
        """A live drive takes the scene; recorded runs wait (SceneHeld) until `release`."""
        with self._lock:
            if self._owner is not None and self._owner is not owner:
                raise SceneHeld("another live drive holds the 3D scene")
            self._owner = owner

    def release(self, owner: object) -> None:
        with self._lock:
            if self._owner is owner:
                self._owner, self._run, self.frame = None, None, None

    @property
    def held(self) -> bool:
        return self._owner is not None

    def _check_owner(self, owner: object | None) -> None:
        if self._owner is not owner:
            raise SceneHeld("a live drive holds the 3D scene; the run is shown when it ends"
                            if owner is None else "this drive does not hold the 3D scene")

    # ------------------------------------------------------------------------------ the run

    def show_run(self, run_path: Path, *, predictions: Mapping[str, np.ndarray] | None = None,
                 colors: Mapping[str, str] | None = None, stride: int = STRIDE,
                 counterfactual: Counterfactual | None = None) -> None:
        """Draw a run's world and trajectory; `predictions` (N, 20) per model are kept for
        `show_moment` calls that give none. `colors`: model name -> '#rrggbb' (the page's,
        `viewer.palette.model_colors` over the workspace's models); others get theirs from
        the names shown. `counterfactual`: one model under every mode, drawn at each moment."""
        with Run(run_path) as run:
            geometry = run_geometry(run, stride)
            steer, motor = future_controls(run.steer, run.motor, stride)  # (N, 10) each
            pose = run.dataset("sim/pose")
            poses = (np.asarray(pose, dtype=np.float64)[:, :3] if pose is not None
                     else dead_reckon(run.steer, run.motor, geometry))
            lead = run.dataset("sim/lead")
            world = {k: run.dataset(f"world/{k}") for k in WORLD_KEYS}
            state = _RunState(Path(run_path), poses, lead, steer, motor, geometry,
                              {k: np.asarray(v, dtype=np.float64)
                               for k, v in (predictions or {}).items()}, counterfactual)
            if counterfactual is not None and len(counterfactual.values) != len(poses):
                raise ValueError(f"counterfactual values of {len(counterfactual.values)} frames "
                                 f"for a run of {len(poses)}")
        with self._lock:
            self._check_owner(None)
            self._new_scene(world, poses[:, :2], geometry.car, colors)
            self._draw_trace(poses[:, :2])
            self._run = state
        self.show_moment(0)

    def _new_scene(self, world: Mapping[str, np.ndarray | None], points: np.ndarray,
                   car: CarParams, colors: Mapping[str, str] | None) -> None:
        scene = self._scene()
        scene.reset()
        scene.set_up_direction("+z")
        self._predicted, self._pose, self.frame = set(), None, None
        self._counterfactual = set()
        self._car, self._colors = car, dict(colors or {})
        self._draw_world(world, points)

    def _draw_trace(self, xy: np.ndarray) -> None:
        if len(xy) >= 2:
            self._scene().add_line_segments("/run/trace", _segments(xy, z=0.01),
                                            TRACE_COLOR, thickness=0.02)

    def _draw_ground(self, bounds: np.ndarray) -> None:
        lo, hi = bounds
        size = float(max(hi - lo) + 10.0)
        centre = (lo + hi) / 2
        self._scene().add_grid("/world/ground", width=size, height=size, cell_size=1.0,
                               section_size=10.0, plane_color=GROUND_COLOR, plane_opacity=1.0,
                               position=(float(centre[0]), float(centre[1]), 0.0))

    def _draw_world(self, world: Mapping[str, np.ndarray | None], points: np.ndarray) -> None:
        """Ground, path surface and edges, shrubs and obstacles; `points` (P, 2) must be on
        the ground too (the driven path)."""
        scene = self._scene()
        c, hw = world.get("centerline"), world.get("half_width")
        points = points if c is None else np.vstack([c, points])
        self._draw_ground(np.array([points.min(axis=0), points.max(axis=0)]))
        if c is not None and len(c) > 1:
            hw = np.full(len(c), 1.0) if hw is None or len(hw) != len(c) else hw
            v, f = path_surface(c, hw)
            scene.add_mesh_simple("/world/path", v, f, color=PATH_COLOR, side="double")
            m = len(c)
            for side, edge in (("left", v[:m, :2]), ("right", v[m:, :2])):
                scene.add_line_segments(f"/world/edge_{side}", _segments(edge, z=0.01),
                                        EDGE_COLOR, thickness=0.03)
        shrubs = world.get("shrubs")
        if shrubs is not None and len(shrubs):
            h = world.get("shrub_height")
            h = shrubs[:, 2] * 1.5 if h is None or len(h) != len(shrubs) else h
            v, f = _unit_sphere()
            scales = np.column_stack([shrubs[:, 2], shrubs[:, 2], h / 2]).astype(np.float32)
            pos = np.column_stack([shrubs[:, :2], h / 2]).astype(np.float32)
            scene.add_batched_meshes_simple(
                "/world/shrubs", v, f, batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(pos), 1)),
                batched_positions=pos, batched_scales=scales, batched_colors=SHRUB_COLOR)
        obstacles = world.get("obstacles")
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
            self._check_owner(None)
            run = self._run
            if run is None:
                raise ViserViewError("no run is shown; call show_run(run) before show_moment")
            n = len(run.poses)
            if not 0 <= frame < n:
                raise IndexError(f"frame {frame} out of range for a run of {n} frames")
            car, dt = run.geometry.car, run.geometry.dt
            gt = predict_paths(run.steer[frame][None], run.motor[frame][None],
                               car=car, dt=dt)[0]  # (11, 2)
            predicted = {}
            for name, row in self._moment_rows(run, frame, predictions).items():
                if np.isfinite(row).all():
                    steer, motor = split_prediction(row[None])  # (1, 10) each
                    predicted[name] = predict_paths(steer, motor, car=car, dt=dt)[0]
            lead = run.lead[frame] if run.lead is not None and frame < len(run.lead) else None
            modes, recorded = _counterfactual_paths(run, frame)
            self._draw_moment(MomentPaths(run.poses[frame], gt, predicted, lead, modes,
                                          recorded))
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

    def _draw_moment(self, m: MomentPaths, *, chase: bool = False) -> None:
        """The car, the lead car, the ground truth and each model's path: replay and live."""
        scene, pose = self._scene(), np.asarray(m.pose, dtype=np.float64)
        self._draw_car(pose, m.lead)
        if m.ground_truth is not None:
            scene.add_line_segments("/moment/ground_truth",
                                    _segments(to_world(m.ground_truth, pose)),
                                    rgb(GROUND_TRUTH), thickness=PATH_THICKNESS)
        colors = {**model_colors(m.predicted), **self._colors}
        for name, path in m.predicted.items():
            node, world = f"/moment/predicted/{name}", to_world(path, pose)
            scene.add_line_segments(node, _segments(world, z=LINE_Z + 0.005),
                                    rgb(colors[name]), thickness=PATH_THICKNESS)
        for name, position in label_positions(m.predicted, pose).items():
            scene.add_label(f"/moment/predicted/{name}/label", name, position=position)
        for stale in self._predicted - set(m.predicted):
            scene.remove_by_name(f"/moment/predicted/{stale}")
        self._predicted = set(m.predicted)
        self._draw_counterfactual(m, pose)
        self._follow(pose, self._pose, chase)
        self._pose = pose

    def _draw_counterfactual(self, m: MomentPaths, pose: np.ndarray) -> None:
        """Every mode's path in its colour, the recorded mode's thicker; stale ones removed."""
        scene = self._scene()
        for mode, path in m.counterfactual.items():
            wide = mode == m.recorded  # under the others, which stay in view on top of it
            scene.add_line_segments(
                f"/moment/counterfactual/{mode}",
                _segments(to_world(path, pose), z=LINE_Z + (0.008 if wide else 0.012)),
                rgb(behavioral_color(mode)),
                thickness=PATH_THICKNESS * (RECORDED_SCALE if wide else COUNTERFACTUAL_SCALE))
        for stale in self._counterfactual - set(m.counterfactual):
            scene.remove_by_name(f"/moment/counterfactual/{stale}")
        self._counterfactual = set(m.counterfactual)

    def _draw_car(self, pose: np.ndarray, lead: np.ndarray | None) -> None:
        scene, car = self._scene(), self._car
        size = (car.length_m, car.width_m, CAR_HEIGHT)
        scene.add_box("/moment/car", color=CAR_COLOR, dimensions=size,
                      position=(float(pose[0]), float(pose[1]), CAR_HEIGHT / 2),
                      wxyz=_yaw_quat(float(pose[2])))
        if lead is not None and np.isfinite(lead).all():
            lx, ly = (float(v) for v in np.asarray(lead)[:2])
            scene.add_box("/moment/lead", color=LEAD_COLOR, dimensions=size,
                          position=(lx, ly, CAR_HEIGHT / 2))
        else:
            scene.remove_by_name("/moment/lead")

    def _follow(self, pose: np.ndarray, previous: np.ndarray | None,
                chase: bool = False) -> None:
        """Move every client's camera with the car, keeping the angle the person chose; a
        client not placed yet (the first moment, or a page that just connected) looks at the
        car from behind. `chase` (live, 10 updates a second): always from behind, since a
        shift computed from the camera a client last reported drifts at that rate."""
        assert self.server is not None  # checked by the callers' _scene()
        behind, target = chase_camera(pose)
        self.server.initial_camera.position = tuple(behind)
        self.server.initial_camera.look_at = tuple(target)
        clients = self.server.get_clients()
        if previous is None or chase:
            self._placed = set()
        self._placed &= set(clients)
        for client_id, client in clients.items():
            with client.atomic():
                if client_id not in self._placed:
                    client.camera.position, client.camera.look_at = behind, target
                    self._placed.add(client_id)
                else:
                    shift = target - chase_camera(previous)[1]
                    client.camera.position = client.camera.position + shift
                    client.camera.look_at = client.camera.look_at + shift

    # ----------------------------------------------------------------------------- live

    def show_live_world(self, owner: object, world: Mapping[str, np.ndarray | None],
                        start: np.ndarray, *, car: CarParams,
                        colors: Mapping[str, str] | None = None) -> None:
        """A live drive's world, drawn as a recorded run's (`world` keys as `WORLD_KEYS`,
        e.g. `multinet.sim.World.to_datasets()` without the `world/` prefix)."""
        with self._lock:
            self._check_owner(owner)
            self._new_scene(world, np.asarray(start, dtype=np.float64)[None, :2], car, colors)

    def show_live_moment(self, owner: object, moment: MomentPaths,
                         trace: np.ndarray | None = None) -> None:
        """The live car where it is now, with its predicted path; `trace`: the driven path
        so far (drawn when given)."""
        with self._lock:
            self._check_owner(owner)
            if trace is not None:
                self._draw_trace(np.asarray(trace, dtype=np.float64))
            self._draw_moment(moment, chase=True)


def _counterfactual_paths(run: _RunState, frame: int) -> tuple[dict[str, np.ndarray], str | None]:
    """The frame's path under each mode (the one trajectory model), and its recorded mode."""
    cf = run.counterfactual
    if cf is None:
        return {}, None
    from multinet.counterfactual import mode_paths

    row = np.asarray(cf.values[frame : frame + 1])  # (1, M, 20)
    if not np.isfinite(row).all():
        return {}, None
    paths = mode_paths(row, run.geometry)[0]  # (M, 11, 2)
    return dict(zip(cf.modes, paths, strict=True)), str(cf.recorded[frame])


def chase_camera(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The default camera (position, look-at) for the car at `pose` (x, y, yaw): behind and
    above it, looking ahead and to its right, so the car shows low and left of the centre,
    where neither viser's panel (top right) nor its notifications (top left) cover it."""
    x, y, yaw = (float(v) for v in pose[:3])
    ahead = np.array([math.cos(yaw), math.sin(yaw)])
    right = np.array([math.sin(yaw), -math.cos(yaw)])
    look = np.array([x, y]) + CHASE_AHEAD * ahead + CHASE_RIGHT * right
    eye = np.array([x, y]) - CHASE_BACK * ahead
    return np.array([eye[0], eye[1], CHASE_UP]), np.array([look[0], look[1], 0.0])


def label_positions(predicted: Mapping[str, np.ndarray],
                    pose: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """Where each model's label goes (model name -> world point): at the end of its path, one
    step higher per model (by sorted name, as the colours), so labels of paths that end close
    together (models that agree, or a car standing still) never sit on one another."""
    out = {}
    for i, name in enumerate(sorted(predicted)):
        end = to_world(np.asarray(predicted[name]), pose)[-1]
        out[name] = (float(end[0]), float(end[1]),
                                                  LABEL_Z + LABEL_STEP * i)
    return out


WORLD_KEYS = ("centerline", "half_width", "shrubs", "shrub_height", "obstacles")


__all__ = [
    "WORLD_KEYS",
    "Counterfactual",
    "MomentPaths",
    "PortInUseError",
    "SceneHeld",
    "ViserScene",
    "ViserViewError",
    "chase_camera",
    "dead_reckon",
    "label_positions",
    "path_surface",
    "to_world",
]
