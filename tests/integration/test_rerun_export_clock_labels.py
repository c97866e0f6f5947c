"""An exported .rrd keeps the run's own capture clock on its `time` timeline and the run's label
edits (issue 14): read back with Rerun's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from multinet.labels import apply_edit
from multinet.runs import Run
from tests.integration.test_rerun_view import read_back, verify
from viewer.cli import main
from viewer.rerun_view import export_rrd

T0 = 1_700_000_000.0  # an imported run's header stamps: seconds since the epoch


def _properties(path: Path) -> dict[str, dict[str, list]]:
    """Recording properties (`send_property`) by name -> column -> values."""
    return {e.removeprefix("/__properties/"): cols for e, cols in _static(path).items()
            if e.startswith("/__properties")}


def _static(path: Path) -> dict[str, dict[str, list]]:
    out: dict[str, dict[str, list]] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        if not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


def test_time_timeline_is_the_runs_capture_time(make_run, tmp_path):
    n = 30
    run = make_run(n=n, encoding="jpeg", timestamps=T0 + 12.5 + np.arange(n) / 30.0)
    out = export_rrd(run, tmp_path / "clock.rrd")
    assert verify(out).returncode == 0
    data = read_back(out)
    times = np.array(data["/steer/ground_truth"]["time"], dtype=np.int64)  # ns since the epoch
    with Run(run) as r:
        np.testing.assert_allclose(times / 1e9, r.timestamps, atol=1e-6)
    assert data["/camera/left"]["time"][0] == data["/steer/ground_truth"]["time"][0]
    # a timestamp timeline (dates), not a duration since the export began
    chunk = next(c for c in rr.chunk.RrdReader(out).stream()
                 if c.entity_path == "/steer/ground_truth" and not c.is_static)
    kind = chunk.to_record_batch().schema.field("time").type
    assert str(kind).startswith("timestamp"), kind


def test_a_simulated_runs_clock_stays_a_duration_from_its_start(make_run, tmp_path):
    run = make_run(n=12, encoding="jpeg", timestamps=5.0 + np.arange(12) / 30.0)
    data = read_back(export_rrd(run, tmp_path / "sim.rrd"))
    assert data["/steer/ground_truth"]["time"][0] == pytest.approx(5e9)  # its own clock
    assert data["/steer/ground_truth"]["time"][3] == pytest.approx(5e9 + 1e8)


def test_label_edits_export_and_read_back_as_they_were(make_run, tmp_path):
    n = 40
    run = make_run(n=n, encoding="jpeg", behavioral=np.array([0] * 20 + [1] * 20))
    with Run(run) as r:
        apply_edit(r, 10, 25, 2, version=0)  # frames 10..24 furtive
        apply_edit(r, 30, 35, 0, version=1)  # frames 30..34 direct
    out = tmp_path / "labels.rrd"
    assert main(["export", "rrd", str(run), "--out", str(out)]) == 0
    data = read_back(out)
    lanes = data["/modes/behavioral"]
    assert lanes["frame"] == [0, 10, 25, 30, 35]
    assert [s[0] for s in lanes["StateChange:state"]] == ["direct", "furtive", "follow",
                                                          "direct", "follow"]
    recorded = data["/modes/recorded"]  # as recorded, beside the labels
    assert recorded["frame"] == [0, 20]
    assert [s[0] for s in recorded["StateChange:state"]] == ["direct", "follow"]
    props = _properties(out)
    labels = next(v for k, v in props.items() if k.endswith("labels"))
    version = next(v for k, v in labels.items() if k.endswith("version"))
    assert version[0] == [2]
    edits = next(v for k, v in labels.items() if k.endswith("edits"))
    text = edits[0][0]
    assert '"start": 10' in text and '"stop": 35' in text


def test_an_unlabelled_run_has_no_recorded_lane(make_run, tmp_path):
    run = make_run(n=12, encoding="jpeg")
    data = read_back(export_rrd(run, tmp_path / "plain.rrd"))
    assert "/modes/recorded" not in data
    assert not any(k.endswith("labels") for k in _properties(tmp_path / "plain.rrd"))
