"""`multinet-view curate`: a trimmed copy that validates, holds exactly the kept frames (JPEG
bytes unchanged), its labels and exclusions re-based; the original untouched; bad ranges exit 2
with one line."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from multinet.labels import (
    apply_edit,
    effective_behavioral,
    exclude_frames,
    labels_path,
    load_labels,
    review_frames,
)
from multinet.moments import MomentConfig, index_run
from multinet.runs import Run, RunWriter
from multinet.validate import validate
from tests.conftest import known_frame
from viewer.cli import main

N = 80
KEEP = [(10, 30), (50, 60)]
KEPT = np.r_[10:30, 50:60]


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def source(tmp_path: Path) -> Path:
    """A JPEG run with a per-frame and a whole-run extra dataset, takeovers and labels."""
    path = tmp_path / "runs" / "drive.h5"
    rng = np.random.default_rng(0)
    with RunWriter(path, source="sim", attrs={"condition": "dusk"}) as w:
        for i in range(N):
            w.append(known_frame(i, 0), known_frame(i, 1), timestamp=i / 30,
                     steer=float(rng.uniform()), motor=float(rng.uniform()),
                     behavioral=i * 3 // N, operation=int(40 <= i < 45) * 2)
        w.add_dataset("sim/speed", np.arange(N, dtype=np.float32), {"units": "m/s"})
        w.add_dataset("world/path", np.zeros((7, 2), np.float32), {"units": "metres"})
        w.set_attrs(takeovers=[{"frame": 5, "reason": "a"}, {"frame": 55, "reason": "b"}])
    with Run(path) as run:
        apply_edit(run, 20, 55, 2, version=0)
        exclude_frames(run, 25, 52, "lens fogged", version=1)
        review_frames(run, 0, 15, version=2)
    return path


def test_curate_writes_a_valid_run_of_exactly_the_kept_frames(source: Path, capsys) -> None:
    before, labels_before = _digest(source), labels_path(source).read_text()
    assert main(["curate", str(source), "--keep", "10:30", "--keep", "50:60",
                 "--out", "drive-clean"]) == 0
    out = source.parent / "drive-clean.h5"
    assert str(out) in capsys.readouterr().out
    assert validate(out) == []
    with Run(source) as old, Run(out) as new:
        assert len(new) == len(KEPT) and new.run_id != old.run_id
        for k, f in enumerate(KEPT.tolist()):
            for cam in ("left", "right"):
                assert new.jpeg(k, cam) == old.jpeg(f, cam)  # byte for byte, no re-encoding
        for name in ("timestamps", "steer", "motor", "behavioral", "operation"):
            np.testing.assert_array_equal(getattr(new, name), getattr(old, name)[KEPT])
        np.testing.assert_array_equal(new.dataset("sim/speed"), KEPT.astype(np.float32))
        np.testing.assert_array_equal(new.dataset("world/path"), np.zeros((7, 2)))
        assert new.dataset_attrs("sim/speed")["units"] == "m/s"
        assert new.attrs["takeovers"] == [{"frame": 25, "reason": "b"}]  # 55 -> 20 + 5
        assert new.attrs["condition"] == "dusk" and new.attrs["source"] == "sim"
        assert new.attrs["curated"] == {"from_run_id": old.run_id, "from_file": "drive.h5",
                                        "keep": [[10, 30], [50, 60]]}
        # the labels come along re-based: modes, exclusions (with their reason), reviews
        np.testing.assert_array_equal(effective_behavioral(new), effective_behavioral(old)[KEPT])
        labels = load_labels(new)
        assert labels.exclusions() == [(15, 22, "lens fogged")]  # 25..29 and 50, 51
        np.testing.assert_array_equal(labels.reviewed(), load_labels(old).reviewed()[KEPT])
        assert labels.edits == [] and labels.version == 1
        # a moment never straddles the cut: the timestamps keep the gap
        frames = index_run(out, MomentConfig(), "all").frames
        assert not any(t - 1 < 20 <= t + 10 for t in frames.tolist())
    assert _digest(source) == before and labels_path(source).read_text() == labels_before


def test_a_run_without_labels_gets_no_sidecar(make_run, tmp_path: Path) -> None:
    path = make_run(n=40, name="plain.h5")
    assert main(["curate", str(path), "--keep", "5:25", "--out", "plain-cut"]) == 0
    out = tmp_path / "plain-cut.h5"
    assert validate(out) == [] and not labels_path(out).exists()
    with Run(out) as new, Run(path) as old:
        assert len(new) == 20
        np.testing.assert_array_equal(new.frame(0), old.frame(5))  # raw frames as they are


@pytest.mark.parametrize("args, says", [
    (["--keep", "30:10"], "keep 30:10 is empty or outside the run's frames 0..80"),
    (["--keep", "0:81"], "outside the run's frames 0..80"),
    (["--keep", "0:20", "--keep", "10:30"], "overlaps or comes before keep 0:20"),
    (["--keep", "40:50", "--keep", "0:10"], "overlaps or comes before"),
    (["--keep", "ten:20"], "give a frame range as A:B"),
    (["--keep=-1:20"], "give a frame range as A:B"),
])
def test_bad_ranges_exit_2_with_one_line_and_write_nothing(source: Path, args, says) -> None:
    files = sorted(source.parent.iterdir())
    done = subprocess.run([sys.executable, "-m", "viewer.cli", "curate", str(source), *args,
                           "--out", "cut"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], done.stderr
    assert sorted(source.parent.iterdir()) == files


def test_an_existing_name_or_a_path_as_name_is_refused(source: Path, capsys) -> None:
    assert main(["curate", str(source), "--keep", "0:10", "--out", "drive"]) == 2
    assert "exists; a cut is written under a new name" in capsys.readouterr().err
    assert main(["curate", str(source), "--keep", "0:10", "--out", "../elsewhere"]) == 2
    assert "one path component" in capsys.readouterr().err
    assert not (source.parent.parent / "elsewhere.h5").exists()


def test_run_writer_takes_stored_jpeg_bytes_of_its_size_only(tmp_path: Path) -> None:
    """What curate copies frames with: JPEG files as they are, checked, never re-encoded."""
    from multinet.runs import encode_jpeg

    good, small = encode_jpeg(known_frame(3, 0)), encode_jpeg(known_frame(3, 0, 40, 60))
    with RunWriter(tmp_path / "j.h5") as w:
        w.append(good, good, timestamp=0.0, steer=0.5, motor=0.5, behavioral=0)
        with pytest.raises(ValueError, match="left JPEG is 40x60, the run is 94x168"):
            w.append(small, good, timestamp=1.0, steer=0.5, motor=0.5, behavioral=0)
    with Run(tmp_path / "j.h5") as run:
        assert run.jpeg(0) == good and len(run) == 1
    with RunWriter(tmp_path / "r.h5", encoding="raw") as w:
        with pytest.raises(ValueError, match="a raw run takes arrays"):
            w.append(good, good, timestamp=0.0, steer=0.5, motor=0.5, behavioral=0)
        w.append(known_frame(0, 0), known_frame(0, 1), timestamp=0.0, steer=0.5, motor=0.5,
                 behavioral=0)
