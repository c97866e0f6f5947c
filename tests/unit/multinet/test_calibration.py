"""Calibration of the closed loop: on the short route set a policy that learnt nothing (the
constant reference) scores below a trained model in every mode. If it did not, autonomy would
not measure driving. The shipped sample models are the trained ones."""

from __future__ import annotations

from pathlib import Path

import pytest

from multinet.checkpoints import list_models
from multinet.closed_loop import DriveConfig, Driver, drive_models, model_policy, reference_drivers
from multinet.closed_loop import summarize as summarize_drives

SAMPLE_MODELS = Path(__file__).resolve().parents[3] / "sample_data" / "models"


@pytest.mark.slow
@pytest.mark.timeout(1800)  # 8 drives of 15 s a mode: minutes on a loaded 2-core machine
@pytest.mark.parametrize("mode", ["direct", "follow", "furtive"])
@pytest.mark.parametrize("model", ["mtl-sample"])
def test_constant_scores_below_a_trained_model_in_every_mode(model: str, mode: str,
                                                             tmp_path: Path) -> None:
    info = next(i for i in list_models(SAMPLE_MODELS) if i.name == model)
    drivers = [*reference_drivers(["constant"]),
               Driver(info.name, info.kind, info.modes, model_policy(info))]
    results = drive_models(drivers, DriveConfig(modes=(mode,), route_set="short"),
                           tmp_path / "drives")
    rows = {(r["model"], r["mode"]): r for r in summarize_drives(results)}
    constant, trained = rows[("constant", mode)], rows[(model, mode)]
    assert constant["n"] == trained["n"] == 4
    assert constant["mean"] < trained["mean"], (mode, constant["autonomy"], trained["autonomy"])
