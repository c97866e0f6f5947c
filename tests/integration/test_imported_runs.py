"""Peers' recordings, imported by the real `multinet-view import` command, open in the server.

The web UI reads runs only through these endpoints (list, detail, signals, frames), so a run
that answers them here is a run the page can show.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from multinet.runs import Run, list_runs
from tests.integration.conftest import start_server, stop_server

FIXTURES = Path(__file__).parents[1] / "fixtures"


def _import(*argv: str) -> None:
    done = subprocess.run([sys.executable, "-m", "viewer.cli", "import", *argv],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr


@pytest.mark.slow
def test_imported_tubs_and_bags_open_in_the_server(tmp_path: Path) -> None:
    ws = tmp_path / "ws"
    _import("donkeycar", str(FIXTURES / "tub_v2"), str(FIXTURES / "tub_v1"), "--out", str(ws))
    _import("rosbag", str(FIXTURES / "car_ros1.bag"), str(FIXTURES / "car_ros2_mcap"),
            "--out", str(ws))
    # servo pulse widths: the assumed -1,1 is refused (issue 26), so the range is given
    _import("rosbag", str(FIXTURES / "car_ros2_sqlite"), "--steer-range", "1000,2000",
            "--motor-range", "1000,2000", "--out", str(ws))
    _import("lerobot", str(FIXTURES / "lerobot_v30_video"), str(FIXTURES / "lerobot_v21"),
            str(FIXTURES / "lerobot_v30_images"), "--out", str(ws))
    files = list_runs(ws / "runs")
    assert len(files) >= 10  # the v2 tub holds two sessions, a LeRobot dataset its episodes
    server = start_server(ws)
    try:
        with server.client() as api:
            listed = {r["name"]: r for r in api.get("/api/v1/runs").json()}
            assert set(listed) == {p.stem for p in files}
            for path in files:
                with Run(path) as run:
                    n, first = len(run), run.jpeg(0, "right")
                row = listed[path.stem]
                assert row["error"] is None and row["frames"] == n
                assert api.get(f"/api/v1/runs/{path.stem}").status_code == 200
                signals = api.get(f"/api/v1/runs/{path.stem}/signals").json()
                assert len(signals["steer"]) == len(signals["operation"]) == n
                frame = api.get(f"/api/v1/runs/{path.stem}/frames/0", params={"camera": "right"})
                assert frame.headers["content-type"] == "image/jpeg"
                assert frame.content == first
    finally:
        stop_server(server.proc)
