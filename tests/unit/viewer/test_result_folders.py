"""The DAgger command writes its table where `GET /api/v1/results` lists it: a folder."""

from __future__ import annotations

import json
from pathlib import Path

from multinet.dagger import DaggerConfig, Iteration
from viewer.commands.dagger import _write
from viewer.routers.results import read_results
from viewer.workspace import Workspace


def test_dagger_results_are_a_listed_folder(tmp_path: Path) -> None:
    ws = Workspace.open(tmp_path / "ws")
    summary = [{"mode": "direct", "mean": 80.0, "n": 1, "autonomy": [80.0], "finished": 1,
                "distance_m": 10.0}]
    its = [Iteration(index=k, model=f"m-it{k}", dataset=f"results/dagger-s/dataset-it{k}.json",
                     runs=1 + k, added_runs=[], added_moments=10 * k, autonomy=80.0 + k,
                     summary=summary, drives=f"runs/dagger/s/it{k}", realtime_factor=3.0)
           for k in range(2)]
    _write(ws.root, "s", DaggerConfig(name="s"), its)
    listed = {r.name: [f.name for f in r.files] for r in read_results(ws)}
    assert listed == {"dagger-s": ["dagger.csv", "dagger.json"]}
    doc = json.loads((ws.results / "dagger-s" / "dagger.json").read_text())
    assert [it["model"] for it in doc["iterations"]] == ["m-it0", "m-it1"]
    rows = (ws.results / "dagger-s" / "dagger.csv").read_text().splitlines()
    assert rows[0].startswith("iteration,model") and len(rows) == 3
    assert not list(ws.results.glob("*.json")), "no loose files the API would not list"
