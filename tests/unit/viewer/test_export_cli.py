"""`multinet-view export`: real runs and real (untrained) checkpoints in, verified .rrd out."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import rerun as rr
import torch

from multinet.checkpoints import save_checkpoint
from multinet.nets import NetConfig, build_net
from viewer.cli import main
from viewer.rerun_web import rerun_executable

MODES = ["direct", "follow", "furtive"]


@pytest.fixture
def workspace(tmp_path, make_run):
    root = tmp_path / "ws"
    for sub in ("runs", "models", "recordings"):
        (root / sub).mkdir(parents=True)
    make_run(n=16, folder=root / "runs", name="drive.h5", encoding="jpeg",
             behavioral=np.array([0] * 8 + [2] * 8))
    torch.manual_seed(0)
    save_checkpoint(root / "models" / "multinet_s0.safetensors", build_net(NetConfig()),
                    {"kind": "multinet", "modes": MODES, "epoch": 1})
    for mode in MODES:
        save_checkpoint(root / "models" / f"mtl_s0-{mode}.safetensors",
                        build_net(NetConfig(kind="mtl")),
                        {"kind": "mtl", "group": "mtl_s0", "mode": mode, "modes": MODES})
    return root


def entities(path) -> dict[str, int]:
    rows: dict[str, int] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def test_export_with_models_by_name(workspace, capsys):
    rc = main(["export", "drive", "--workspace", str(workspace),
               "--models", "multinet_s0", "mtl_s0", "--batch-size", "5"])
    assert rc == 0
    out = workspace / "recordings" / "drive.rrd"
    assert out.name in capsys.readouterr().out
    verify = subprocess.run([str(rerun_executable()), "rrd", "verify", str(out)],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    rows = entities(out)
    assert rows["/camera/left"] == 16 and rows["/camera/right"] == 16
    assert rows["/steer/ground_truth"] == 16
    for model in ("multinet_s0", "mtl_s0"):
        assert rows[f"/steer/{model}"] == 15  # moments 0..14 predict frames 1..15
        assert rows[f"/camera/left/path/{model}"] == 16


def test_export_run_file_and_replace(workspace, tmp_path):
    run = workspace / "runs" / "drive.h5"
    out = tmp_path / "x.rrd"
    out.write_bytes(b"old")
    assert main(["export", str(run), "--out", str(out)]) == 0
    assert entities(out)["/camera/left"] == 16  # replaced, atomically, by a real recording
    assert not list(tmp_path.glob(".*partial"))


@pytest.mark.parametrize("argv, message", [
    (["export", "nope.h5", "--out", "x.rrd"], "no such run file"),
    (["export", "{run}", "--out", "x.txt"], "must be an .rrd file"),
    (["export", "ghost", "--workspace", "{ws}"], "no run named 'ghost'"),
    (["export", "drive", "--workspace", "{ws}", "--models", "nobody"], "no model 'nobody'"),
    (["export", "{run}", "--stride", "0"], "at least 1"),
])
def test_user_errors_are_one_line(workspace, tmp_path, capsys, argv, message):
    argv = [a.format(run=workspace / "runs" / "drive.h5", ws=workspace) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not list((workspace / "recordings").iterdir())


def test_export_with_a_saliency_layer(workspace):
    rc = main(["export", "drive", "--workspace", str(workspace), "--models", "multinet_s0",
               "--saliency", "multinet_s0", "--saliency-every", "4", "--saliency-output", "motor"])
    assert rc == 0
    out = workspace / "recordings" / "drive.rrd"
    verify = subprocess.run([str(rerun_executable()), "rrd", "verify", str(out)],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    rows = entities(out)
    for side in ("left", "right"):
        assert rows[f"/camera/{side}/saliency/multinet_s0"] == 4  # frames 0, 4, 8, 12
    assert "/camera/left/saliency/mtl_s0" not in rows  # only the model asked for


def test_export_saliency_refusals_are_one_line(workspace, capsys):
    argv = ["export", "drive", "--workspace", str(workspace), "--saliency"]
    assert main([*argv, "multinet_s0", "--saliency-every", "0"]) == 2
    assert "--saliency-every must be at least 1" in capsys.readouterr().err
    assert main([*argv, "nope"]) == 2
    assert "no model 'nope'" in capsys.readouterr().err
    assert not (workspace / "recordings" / "drive.rrd").exists()


def test_the_export_job_takes_the_saliency_option(workspace):
    from viewer.job_args import JobParamsError, build_argv
    from viewer.workspace import Workspace

    ws = Workspace.open(workspace, create=False)
    argv = build_argv("export", {"run": "drive", "saliency": "multinet_s0"}, ws)
    assert argv[argv.index("--saliency") + 1] == "multinet_s0"
    with pytest.raises(JobParamsError, match="saliency"):
        build_argv("export", {"run": "drive", "saliency": "/etc/passwd.safetensors"}, ws)
