"""`multinet-view validate` and `info`: exit codes and output, in-process and as a real process."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from multinet.labels import apply_edit
from multinet.runs import Run
from viewer.cli import main

# 60 frames at 30 Hz: 15 direct then 45 furtive; 30 expert, 20 autonomous, 10 correctional
BEHAVIORAL = np.array([0] * 15 + [2] * 45)
OPERATION = np.array([0] * 30 + [1] * 20 + [2] * 10)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "viewer.cli", *args], capture_output=True,
                          text=True, timeout=60)


def _broken(make_run, name: str = "bad.h5") -> Path:
    """Two problems: steer outside [0, 1] at frame 3, and no /mode/operation."""
    path = make_run(n=10, name=name)
    with h5py.File(path, "r+") as f:
        steer = f["control/steer"][...]
        steer[3] = 1.5
        f["control/steer"][...] = steer
        del f["mode/operation"]
    return path


def test_help_lists_the_commands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "validate" in out and "info" in out


def test_validate_a_good_run(make_run, capsys: pytest.CaptureFixture[str]) -> None:
    path = make_run(n=5)
    assert main(["validate", str(path)]) == 0
    assert capsys.readouterr().out == f"{path}: ok\n"


def test_validate_lists_one_line_per_problem(make_run, capsys) -> None:
    good, bad = make_run(n=5, name="good.h5"), _broken(make_run)
    missing = bad.with_name("missing.h5")
    assert main(["validate", str(good), str(bad), str(missing)]) == 2
    captured = capsys.readouterr()
    assert captured.out == f"{good}: ok\n"
    lines = captured.err.splitlines()
    assert len(lines) == 3, lines
    assert lines[0].startswith(f"{bad}: /control/steer: values outside [0, 1]")
    assert lines[1] == f"{bad}: missing dataset /mode/operation"
    assert lines[2] == f"{missing}: no such file: {missing}"


def test_validate_a_folder(make_run, tmp_path: Path, capsys) -> None:
    make_run(n=4, name="a.h5")
    _broken(make_run, "b.h5")
    assert main(["validate", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert f"{tmp_path / 'a.h5'}: ok" in captured.out
    assert all(line.startswith(str(tmp_path / "b.h5")) for line in captured.err.splitlines())


def test_validate_an_empty_folder(tmp_path: Path, capsys) -> None:
    assert main(["validate", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == "no run files found"


def test_info_reports_frames_duration_modes_corrections_autonomy(make_run, capsys) -> None:
    path = make_run(n=60, behavioral=BEHAVIORAL, operation=OPERATION, encoding="jpeg")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == str(path)
    assert out[1].split() == ["frames", "60", "(168x94,", "jpeg,", "30", "Hz)"]
    assert out[2].split() == ["duration", "2.0", "s"]
    assert out[3].split(None, 1) == ["modes", "direct 0.5 s, follow 0.0 s, furtive 1.5 s"]
    assert out[4].split(None, 1) == ["corrections", "1: frames 50-59"]
    # autonomy = (1 - 10 correctional / (20 autonomous + 10 correctional)) x 100
    assert out[5].split() == ["autonomy", "66.7", "%"]


def test_info_shows_the_labels_as_edited(make_run, capsys) -> None:
    path = make_run(n=60, behavioral=BEHAVIORAL, operation=OPERATION)
    with Run(path) as run:
        apply_edit(run, 0, 30, 1, version=0)  # the first second becomes follow
    assert main(["info", str(path)]) == 0
    assert "direct 0.0 s, follow 1.0 s, furtive 1.0 s" in capsys.readouterr().out


def test_info_on_an_expert_run_and_a_folder(make_run, tmp_path: Path, capsys) -> None:
    make_run(n=30, name="a.h5")
    make_run(n=15, name="b.h5")
    assert main(["info", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("frames      ") == 2
    assert "autonomy    n/a (expert driving only)" in out and "corrections 0\n" in out


def test_info_on_a_broken_run_is_one_line(make_run, capsys) -> None:
    path = _broken(make_run)
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"multinet-view info: {path}: not a valid run: /control/steer")
    assert "(and 1 more)" in err and f"multinet-view validate {path}" in err


def test_info_on_a_missing_path(tmp_path: Path, capsys) -> None:
    assert main(["info", str(tmp_path / "nope.h5")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_info_on_a_folder_without_runs(tmp_path: Path, capsys) -> None:
    assert main(["info", str(tmp_path)]) == 2
    assert "no run files" in capsys.readouterr().err


def test_as_a_real_process(make_run, tmp_path: Path) -> None:
    good = make_run(n=30, behavioral=BEHAVIORAL[:30], operation=OPERATION[30:])
    bad = _broken(make_run)
    ok = _cli("validate", str(good))
    assert (ok.returncode, ok.stdout, ok.stderr) == (0, f"{good}: ok\n", "")
    failed = _cli("validate", str(good), str(bad))
    assert failed.returncode == 2 and len(failed.stderr.splitlines()) == 2
    info = _cli("info", str(good))
    assert info.returncode == 0 and "frames      30" in info.stdout
    broken = _cli("info", str(bad))
    assert broken.returncode == 2 and len(broken.stderr.splitlines()) == 1
    assert "Traceback" not in broken.stderr
    usage = _cli("info")
    assert usage.returncode == 2 and "usage:" in usage.stderr


@pytest.mark.skipif(shutil.which("multinet-view") is None, reason="console script not installed")
def test_console_script(make_run) -> None:
    path = make_run(n=3)
    done = subprocess.run(["multinet-view", "validate", str(path)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stdout == f"{path}: ok\n"
