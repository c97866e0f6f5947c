"""The experiment's closed-loop half: every trial's model drives the route set; Table 3, the
correlation of validation loss with autonomy per mode, the files the Evaluate tab shows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from multinet.experiment_loop import correlation
from multinet.validate import validate
from tests.experiment_workspace import SMOKE_ARGS, make_experiment_workspace
from viewer.cli import main


def test_correlation_is_pearson_with_a_fisher_interval() -> None:
    x = [0.1, 0.2, 0.3, 0.5, 0.4, 0.9]
    y = [90.0, 85.0, 80.0, 60.0, 70.0, 40.0]
    c = correlation(x, y)
    assert c["n"] == 6 and c["r"] == pytest.approx(np.corrcoef(x, y)[0, 1])
    assert c["low"] < c["r"] < c["high"] <= 1 and c["r"] < -0.9
    assert correlation([1, 2], [3, 4])["r"] is None  # two points: undefined
    assert correlation([1, 2, 3], [5, 5, 5])["r"] is None  # no variation: undefined
    assert correlation([1, None, 3, 4], [1, 2, None, 4])["n"] == 2


@pytest.mark.slow
@pytest.mark.timeout(1800)  # trains and drives: minutes on a loaded 2-core machine
def test_the_smoke_preset_trains_drives_and_writes_both_tables(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture
                                                              ) -> None:
    ws = make_experiment_workspace(tmp_path / "ws")
    assert main(["experiment", str(ws), *SMOKE_ARGS, "--name", "smoke"]) == 0
    out = capsys.readouterr().out
    assert "autonomy % on smoke-v1" in out and "val loss vs autonomy, direct" in out
    folder = ws / "results" / "smoke"
    doc = json.loads((folder / "experiment.json").read_text())
    assert doc["route_set"]["label"] == "smoke-v1" and len(doc["route_set"]["fingerprint"]) == 16
    assert set(doc["autonomy"]) == {"multinet", "mtl"}
    for kind in doc["autonomy"].values():
        for mean, low, high in kind.values():
            assert 0 <= mean <= 100 and (low is None or low <= mean <= high)
    models = doc["models"]
    assert set(models) == {"constant", "multinet-trial0", "multinet-trial1", "mtl-trial0",
                           "mtl-trial1"}
    for mode, c in doc["correlation"].items():
        assert c["n"] == 4, mode  # every trained model, not the references
    drives = [d for m in models.values() for ds in m["drives"].values() for d in ds]
    assert len(drives) == 5 * 3 * 2  # drivers x modes x routes
    for d in drives:
        assert d["run"].startswith("drives--smoke--")
        path = ws / "runs" / "drives" / "smoke" / (d["run"].split("--")[-1] + ".h5")
        assert validate(path) == []
    for name in ("table2.png", "table3.png", "scatter.png", "loss_direct.png"):
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    rows = (folder / "autonomy.csv").read_text().splitlines()
    assert rows[0] == "driver,mode,autonomy_mean,ci95_low,ci95_high,n" and len(rows) == 1 + 3 * 3
    assert (folder / "correlation.csv").read_text().startswith("mode,r,ci95_low")
