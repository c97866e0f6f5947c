"""The health report on real run files: planted flicker, stills, jerks, gaps and mislabelled
stretches are found; the sample's clean expert runs give nothing."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from multinet.health import (
    FLICKER_SECONDS,
    RunData,
    finding_counts,
    mode_totals,
    report,
)
from multinet.labels import apply_edit
from multinet.runs import Run, list_runs
from tests.health_runs import SAMPLE, copy_run


@pytest.fixture
def workspace(tmp_path: Path) -> Path:
    """The sample's expert runs, copied (the planted runs join them)."""
    for p in list_runs(SAMPLE):
        if "expert" in p.name:
            shutil.copy(p, tmp_path / p.name)
    return tmp_path


def health_of(folder: Path) -> dict:
    runs = [Run(p) for p in list_runs(folder)]
    try:
        return {h.run: h for h in report([RunData.of(r.path.stem, r) for r in runs])}
    finally:
        for r in runs:
            r.close()


def kinds(h) -> list[str]:  # noqa: ANN001 - a RunHealth
    return [f.kind for f in h.findings]


def test_clean_expert_runs_have_no_findings(workspace: Path) -> None:
    reports = health_of(workspace)
    for name in ("sim-01-direct-day-expert", "sim-02-follow-day-wet-expert",
                 "sim-03-furtive-evening-expert", "sim-04-direct-then-furtive-night-expert",
                 "sim-06-furtive-day-mud-expert"):
        assert reports[name].findings == [], (name, reports[name].findings)
        assert reports[name].usable_moments > 900  # 930 frames, all expert, no gaps
    # sim-05 is the simulator doing what issue 23 asked, and the report says so: in its follow
    # half the lead car stops and the car waits behind it for 2 s ("still"); in its direct half
    # the expert speeds up on open stretches (3.4-4.0 m/s, docs/SIMULATOR.md), faster than
    # direct's usual band in this workspace ("speed"). Nothing else is reported.
    sim05 = reports["sim-05-follow-then-direct-evening-expert"]
    assert [(f.kind, f.mode) for f in sim05.findings] == [
        ("still", "follow"), ("speed", "direct"), ("speed", "direct")]
    assert sim05.usable_moments > 900


def test_planted_flicker_still_jerk_and_gap(workspace: Path) -> None:
    src = SAMPLE / "sim-01-direct-day-expert.h5"
    with Run(src) as r:
        b, m, s, t = (np.array(x) for x in (r.behavioral, r.motor, r.steer, r.timestamps))
    b[400:410] = 2  # 0.33 s of furtive inside direct driving: a mis-click
    m[600:720] = 0.5  # 4 s standing
    s[200:260] = np.where(np.arange(60) % 2, 0.2, 0.8)  # 2 s of steering flipped every frame
    t[800:] += 0.5  # 15 frames' worth dropped after frame 799
    copy_run(src, workspace / "planted.h5", behavioral=b, motor=m, steer=s, timestamps=t)
    h = health_of(workspace)["planted"]
    by = {f.kind: f for f in h.findings}
    assert by["flicker"].start == 400 and by["flicker"].stop == 410
    assert by["flicker"].mode == "furtive"
    assert 600 <= by["still"].start <= 605 and by["still"].stop == 720
    assert "4.0 s" in by["still"].message
    assert by["jerk"].start <= 205 and by["jerk"].stop >= 255 and "steer" in by["jerk"].message
    assert (by["gap"].start, by["gap"].stop) == (799, 801) and "15 frames" in by["gap"].message
    assert h.usable_moments == 919 - 11  # no moment spans the gap: t = 790..800 are lost
    assert 10 / 30 < FLICKER_SECONDS


def test_planted_mislabelled_stretch_through_the_sidecar(workspace: Path) -> None:
    """Slow furtive driving relabelled direct (a real sidecar edit) is unlike direct's speed,
    learnt from the other runs; the same stretch as recorded is fine."""
    path = copy_run(SAMPLE / "sim-03-furtive-evening-expert.h5", workspace / "relabelled.h5")
    assert health_of(workspace)["relabelled"].findings == []
    with Run(path) as run:
        apply_edit(run, 300, 600, 0, version=0)  # direct
    h = health_of(workspace)["relabelled"]
    assert kinds(h) == ["speed"]
    f = h.findings[0]
    assert f.mode == "direct" and 290 <= f.start <= 320 and 580 <= f.stop <= 600
    assert "usual for furtive" in f.message


def test_follow_without_lead_car(workspace: Path) -> None:
    """A direct run (the simulator recorded no lead car) partly labelled follow."""
    src = SAMPLE / "sim-01-direct-day-expert.h5"
    with Run(src) as r:
        b = np.array(r.behavioral)
    b[300:500] = 1
    copy_run(src, workspace / "nolead.h5", behavioral=b)
    h = health_of(workspace)["nolead"]
    lead = [f for f in h.findings if f.kind == "lead"]
    assert [(f.start, f.stop, f.mode) for f in lead] == [(300, 500, "follow")]
    assert "no lead car" in lead[0].message


def test_totals_per_mode(workspace: Path) -> None:
    reports = list(health_of(workspace).values())
    totals = {m.mode: m for m in mode_totals(reports)}
    assert set(totals) == {"direct", "follow", "furtive"}
    assert totals["direct"].seconds == pytest.approx(2 * 930 / 30, rel=0.01)
    assert totals["direct"].usable_moments == 2 * 919
    assert finding_counts(reports) == {"still": 1, "speed": 2}  # sim-05 (see above)


def test_excluded_frames_leave_the_usable_moments_and_the_profiles(workspace: Path) -> None:
    """An exclusion removes every moment with a frame in it (t-1 .. t+10) from `usable`, and
    its frames from the speed profiles; the labels digest changes, and comes back on undo."""
    from multinet.labels import exclude_frames, load_labels, undo_edit
    from multinet.provenance import run_labels

    path = copy_run(SAMPLE / "sim-01-direct-day-expert.h5", workspace / "cut.h5")
    before = health_of(workspace)["cut"]
    with Run(path) as run:
        digest = run_labels(run)["digest"]
        exclude_frames(run, 100, 200, "a person walked by", version=0)
        after = health_of(workspace)["cut"]
        assert after.excluded_frames == 100
        assert before.usable_moments - after.usable_moments == 100 + 11  # t = 89 .. 200
        assert run_labels(run)["digest"] != digest
        undo_edit(run, version=load_labels(run).version)
        assert run_labels(run)["digest"] == digest


def test_a_hostile_run_gets_a_report_not_a_crash(workspace: Path) -> None:
    """Signals no writer of ours makes (equal and NaN timestamps, NaN and out-of-range controls,
    modes beyond the names) give a report, whatever it says."""
    import h5py

    path = copy_run(SAMPLE / "sim-02-follow-day-wet-expert.h5", workspace / "hostile.h5")
    with h5py.File(path, "r+") as f:
        n = f["camera/timestamp"].shape[0]
        f["camera/timestamp"][...] = np.where(np.arange(n) % 7 == 0, np.nan, 1.0)
        f["control/motor"][...] = np.where(np.arange(n) % 5 == 0, np.nan, 7.0)
        f["control/steer"][...] = -np.inf
        f["mode/behavioral"][...] = 200
        f["mode/operation"][...] = 9
        del f["sim/lead"]
        f["sim/lead"] = np.full((3, 2), np.nan)  # the wrong length: ignored
    reports = health_of(workspace)
    assert reports["hostile"].frames == 930 and isinstance(reports["hostile"].findings, list)
    # and it does not poison the speed profiles the other runs are judged by
    assert reports["sim-01-direct-day-expert"].findings == []
