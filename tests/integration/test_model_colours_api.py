"""A model keeps its colour for life, over real HTTP: training one more model (a checkpoint that
sorts first) moves no listed model's colour in /models or /scores, and `export`'s Rerun
recording takes the same colours (viewer.commands.export); the book lies in models/."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.integration.conftest import Server, start_server, stop_server, write_run
from tests.mode_blind import write_mode_blind
from viewer.model_colours import BOOK


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("colours") / "workspace"
    (root / "runs").mkdir(parents=True)
    write_run(root / "runs" / "a.h5", n=60)
    for name in ("multinet-sample", "mtl-sample"):
        write_mode_blind(root / "models", name)
    s = start_server(root, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


def colours(server: Server) -> dict[str, str]:
    with server.client() as c:
        return {m["name"]: m["color"] for m in c.get("/api/v1/models").json()}


def test_a_new_model_moves_no_colour_and_the_book_keeps_them(server: Server) -> None:
    before = colours(server)
    assert set(before) == {"multinet-sample", "mtl-sample"}
    write_mode_blind(server.workspace / "models", "a-quick")  # sorts before both
    after = colours(server)
    assert {k: after[k] for k in before} == before
    assert after["a-quick"] not in before.values()
    book = json.loads((server.workspace / "models" / BOOK).read_text())
    assert book["colours"] == after


def test_the_rerun_export_takes_the_workspace_colours(server: Server) -> None:
    from viewer.commands.export import _workspace_colors

    assert _workspace_colors(Path(server.workspace)) == colours(server)
