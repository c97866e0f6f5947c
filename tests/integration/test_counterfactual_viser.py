"""viser: a model's path under every mode at the moment, each in its mode's colour, the
recorded mode's thicker, from the one trajectory model; gone when the run is shown without."""

from __future__ import annotations

import numpy as np

from multinet.counterfactual import mode_paths
from multinet.runs import Run
from multinet.trajectory import run_geometry, to_world
from tests.integration.test_viser_view import nodes, world_run
from tests.mode_blind import MODES
from viewer.palette import BEHAVIORAL, rgb
from viewer.viser_view import Counterfactual, ViserScene

N = 30


def _values() -> np.ndarray:
    """(N, 3, 20): direct steers left, follow straight, furtive right; motor 0.65."""
    values = np.empty((N, 3, 20), np.float32)
    for k, steer in enumerate((0.3, 0.5, 0.7)):
        values[:, k, :10], values[:, k, 10:] = steer, 0.65
    return values


def test_every_modes_path_at_the_moment(tmp_path):
    path, pose = world_run(tmp_path / "sim.h5", n=N)
    recorded = np.array(["direct"] * 10 + ["follow"] * 10 + ["furtive"] * 10)
    values = _values()
    with ViserScene() as scene:
        scene.show_run(path, counterfactual=Counterfactual(values, tuple(MODES), recorded))
        scene.show_moment(15)
        handles = scene.server.scene._handle_from_node_name
        with Run(path) as run:
            geo = run_geometry(run, 1)
        paths = mode_paths(values[15:16], geo)[0]  # (3, 11, 2)
        widths = {}
        for k, mode in enumerate(MODES):
            h = handles[f"/moment/counterfactual/{mode}"]
            np.testing.assert_allclose(h.points[-1, 1, :2], to_world(paths[k], pose[15])[-1],
                                       atol=1e-4)  # the path's end, in the world
            assert tuple(np.asarray(h.colors).reshape(-1, 3)[0]) == rgb(BEHAVIORAL[mode])
            widths[mode] = h.thickness
        assert widths["follow"] > widths["direct"] == widths["furtive"]  # follow is recorded
        ends = [handles[f"/moment/counterfactual/{m}"].points[-1, 1, 1] for m in MODES]
        assert ends[0] != ends[2]  # left and right of each other: three paths, not one
        scene.show_moment(25)
        assert scene.server.scene._handle_from_node_name[
            "/moment/counterfactual/furtive"].thickness == widths["follow"]
        scene.show_run(path)  # no counterfactual: the paths go
        assert not any(n.startswith("/moment/counterfactual/") for n in nodes(scene))
