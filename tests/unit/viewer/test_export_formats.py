"""`multinet-view export mcap|donkeycar|rrd`: real runs out, read back by the peers' own readers
(the `mcap` reader, rosbags, DonkeyCar's tub layout and, where installed, DonkeyCar's `Tub`) and
imported again: the same run, frames within JPEG loss."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import save_checkpoint
from multinet.labels import apply_edit, effective_behavioral
from multinet.nets import NetConfig, build_net
from multinet.runs import Run
from viewer.cli import main

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures"
T0 = 1_700_000_000.0
N = 40
OPERATION = np.array([0] * 10 + [1] * 10 + [2] * 5 + [1] * 10 + [0] * 5)
BEHAVIORAL = np.array([0] * 20 + [1] * 20)
EDITED = np.array([0] * 5 + [2] * 10 + [0] * 5 + [1] * 20)  # frames 5..14 relabelled furtive


@pytest.fixture
def workspace(tmp_path, make_run) -> Path:
    root = tmp_path / "ws"
    for sub in ("runs", "models", "recordings"):
        (root / sub).mkdir(parents=True)
    steer = 0.5 + 0.4 * np.sin(np.arange(N) / 6)
    motor = np.linspace(0.55, 0.8, N)
    path = make_run(n=N, folder=root / "runs", name="drive.h5", encoding="jpeg",
                    behavioral=BEHAVIORAL, operation=OPERATION, steer=steer, motor=motor,
                    timestamps=T0 + np.arange(N) / 30.0)
    with Run(path) as run:
        apply_edit(run, 5, 15, 2, version=0)
        assert effective_behavioral(run).tolist() == EDITED.tolist()
    return root


def _same_run(original: Path, back: Path, *, stereo: bool, time_atol: float) -> None:
    """The re-imported run is the exported one: values, effective modes, corrections, frames."""
    with Run(original) as a, Run(back) as b:
        assert len(b) == len(a)
        np.testing.assert_allclose(b.timestamps, a.timestamps, atol=time_atol)
        np.testing.assert_allclose(b.steer, a.steer, atol=1e-6)  # float32 rounding
        np.testing.assert_allclose(b.motor, a.motor, atol=1e-6)
        assert b.behavioral.tolist() == EDITED.tolist()  # the labels as a person left them
        assert b.operation.tolist() == OPERATION.tolist()  # corrections included
        for i in (0, N // 2, N - 1):
            for side in ("left", "right"):
                want = a.frame(i, side if stereo else "left").astype(int)
                assert np.abs(b.frame(i, side).astype(int) - want).mean() < 3  # JPEG loss


def _mcap_messages(path: Path) -> dict[str, list]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
    return out


def test_mcap_export_is_read_by_the_mcap_reader_and_rosbags(workspace, tmp_path, capsys):
    out = tmp_path / "drive.mcap"
    assert main(["export", "mcap", "drive", "--workspace", str(workspace), "--out",
                 str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    msgs = _mcap_messages(out)
    assert set(msgs) == {"/camera/left/image/compressed", "/camera/right/image/compressed",
                         "/controls", "/mode/behavioral", "/mode/operation",
                         "/camera/left/calibration", "/camera/right/calibration",
                         "/transform/car", "/transform/cameras"}
    left = msgs["/camera/left/image/compressed"]
    assert len(left) == N and {s for s, _, _ in left} == {"foxglove_msgs/msg/CompressedImage"}
    with Run(workspace / "runs" / "drive.h5") as run:
        assert bytes(left[7][2].data) == run.jpeg(7, "left")  # the stored bytes, unchanged
        t7 = round(run.timestamps[7] * 1e9)
        assert left[7][1] == t7  # log time = capture time
        assert left[7][2].timestamp.sec * 10**9 + left[7][2].timestamp.nanosec == t7
        controls = msgs["/controls"]
        np.testing.assert_allclose([m.steer for _, _, m in controls], 2 * run.steer - 1,
                                   atol=1e-6)
    assert [m.data for _, _, m in msgs["/mode/behavioral"]] == ["direct", "furtive", "direct",
                                                               "follow"]
    assert [m.data for _, _, m in msgs["/mode/operation"]] == [
        "expert", "autonomous", "correctional", "autonomous", "expert"]

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        counts = {name: t.msgcount for name, t in reader.topics.items()}
        assert counts["/controls"] == N and counts["/mode/operation"] == 5
        conn = next(c for c in reader.connections if c.topic == "/controls")
        _, _, raw = next(reader.messages(connections=[conn]))
        first = reader.deserialize(raw, conn.msgtype)
        assert first.steer == pytest.approx(float(2 * (0.5) - 1), abs=1e-6)


def test_mcap_export_then_import_is_the_same_run(workspace, tmp_path):
    out = tmp_path / "drive.mcap"
    assert main(["export", "mcap", str(workspace / "runs" / "drive.h5"), "--out", str(out)]) == 0
    back = tmp_path / "back"
    assert main(["import", "rosbag", str(out), "--out", str(back)]) == 0
    _same_run(workspace / "runs" / "drive.h5", back / "runs" / "drive.h5", stereo=True,
              time_atol=1e-6)


def test_mcap_export_carries_a_models_path(workspace, tmp_path):
    from multinet.predict import split_prediction
    from multinet.trajectory import predict_paths, run_geometry

    torch.manual_seed(0)
    save_checkpoint(workspace / "models" / "multinet_s0.safetensors", build_net(NetConfig()),
                    {"kind": "multinet", "modes": ["direct", "follow", "furtive"], "epoch": 1})
    out = tmp_path / "drive.mcap"
    assert main(["export", "mcap", "drive", "--workspace", str(workspace), "--out", str(out),
                 "--models", "multinet_s0", "--batch-size", "8"]) == 0
    paths = _mcap_messages(out)["/model/multinet_s0/path"]
    assert {s for s, _, _ in paths} == {"foxglove_msgs/msg/PosesInFrame"}
    assert len(paths) == N  # one per moment
    first = paths[0][2]
    assert first.frame_id == "base_link" and len(first.poses) == 11
    xy = np.array([[[p.position.x, p.position.y] for p in m.poses] for _, _, m in paths])
    # the path the one trajectory model gives for each moment's own prediction
    from multinet.checkpoints import list_models, load_predictor
    from multinet.predict import predict_run

    info = list_models(workspace / "models")[0]
    run_file = workspace / "runs" / "drive.h5"
    pred = predict_run(load_predictor(info), run_file, EDITED, 8, None)
    steer, motor = split_prediction(pred)
    with Run(run_file) as run:
        geo = run_geometry(run, 1)
    want = predict_paths(steer, motor, car=geo.car, dt=geo.dt)
    np.testing.assert_allclose(xy, want, atol=1e-9)
    assert paths[3][1] == round((T0 + 3 / 30.0) * 1e9)  # at the moment's capture time


def test_donkeycar_tub_has_donkeycars_layout_field_by_field(workspace, tmp_path):
    tub = tmp_path / "tub"
    assert main(["export", "donkeycar", "drive", "--workspace", str(workspace), "--out",
                 str(tub)]) == 0
    ours = (tub / "manifest.json").read_text().splitlines()
    theirs = (FIXTURES / "tub_v2" / "manifest.json").read_text().splitlines()
    assert len(ours) == len(theirs) == 5
    inputs, types = json.loads(ours[0]), json.loads(ours[1])
    real = dict(zip(json.loads(theirs[0]), json.loads(theirs[1]), strict=True))
    for key, kind in zip(inputs, types, strict=True):  # every field typed as DonkeyCar types it
        assert real.get(key, kind) == kind
    assert set(json.loads(ours[3])) == set(json.loads(theirs[3]))  # created_at, sessions
    assert set(json.loads(ours[3])["sessions"]) == set(json.loads(theirs[3])["sessions"])
    catalog = json.loads(ours[4])
    assert set(catalog) == set(json.loads(theirs[4]))
    assert catalog["current_index"] == N and catalog["paths"] == ["catalog_0.catalog"]
    lines = (tub / "catalog_0.catalog").read_bytes().split(b"\n")[:-1]
    meta = json.loads((tub / "catalog_0.catalog_manifest").read_text())
    real_meta = json.loads((FIXTURES / "tub_v2" / "catalog_0.catalog_manifest").read_text())
    assert set(meta) == set(real_meta)
    assert meta["line_lengths"] == [len(x) + 1 for x in lines]  # bytes with the newline
    real_record = json.loads((FIXTURES / "tub_v2" / "catalog_0.catalog").read_text()
                             .splitlines()[0])
    record = json.loads(lines[0])
    assert list(record) == sorted(record)  # DonkeyCar sorts a record's keys
    private = {"_index", "_session_id", "_timestamp_ms"}
    assert private <= set(record) and private <= set(real_record)
    assert record["_timestamp_ms"] == round(T0 * 1000)
    assert (tub / "images" / record["cam/image_array"]).read_bytes()[:2] == b"\xff\xd8"
    assert record["cam/image_array"] == "0_cam_image_array_.jpg"
    assert real_record["cam/image_array"] == "0_cam_image_array_.jpg"  # the same naming


def test_donkeycar_export_then_import_is_the_same_run(workspace, tmp_path):
    tub = tmp_path / "tub"
    assert main(["export", "donkeycar", "drive", "--workspace", str(workspace), "--out",
                 str(tub)]) == 0
    back = tmp_path / "back"
    assert main(["import", "donkeycar", str(tub), "--out", str(back), "--name", "drive"]) == 0
    _same_run(workspace / "runs" / "drive.h5", back / "runs" / "drive.h5", stereo=False,
              time_atol=5e-4)  # whole milliseconds


def _donkeycar_python() -> str | None:
    """An interpreter with the real donkeycar package (it pins its own numpy, so a venv)."""
    for candidate in (os.environ.get("MULTINET_DONKEYCAR_PYTHON"), "/work/venv-donkey/bin/python"):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


@pytest.mark.skipif(_donkeycar_python() is None,
                    reason="no donkeycar interpreter (set MULTINET_DONKEYCAR_PYTHON)")
def test_donkeycars_own_tub_reads_our_tub(workspace, tmp_path):
    tub = tmp_path / "tub"
    assert main(["export", "donkeycar", "drive", "--workspace", str(workspace), "--out",
                 str(tub)]) == 0
    script = (FIXTURES / "make_fixtures" / "read_tub.py")
    done = subprocess.run([_donkeycar_python(), str(script), str(tub)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["n"] == N and got["image_shape"] == [94, 168, 3]
    with Run(workspace / "runs" / "drive.h5") as run:
        np.testing.assert_allclose(got["angle"], 2 * run.steer - 1, atol=1e-6)
        np.testing.assert_allclose(got["throttle"], 2 * run.motor - 1, atol=1e-6)
    assert got["mode"] == ["user"] * 10 + ["local"] * 10 + ["user"] * 5 + ["local"] * 10 \
        + ["user"] * 5
    assert got["label"][5:15] == ["furtive"] * 10


def test_rrd_is_still_the_default_and_a_named_format(workspace, tmp_path):
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    assert main(["export", "drive", "--workspace", str(workspace), "--out", str(a)]) == 0
    assert main(["export", "rrd", "drive", "--workspace", str(workspace), "--out", str(b)]) == 0
    assert a.stat().st_size > 0 and b.stat().st_size > 0


@pytest.mark.parametrize("argv, message", [
    (["export", "mcap", "drive", "--workspace", "{ws}"], "export mcap needs --out FILE.mcap"),
    (["export", "mcap", "drive", "--workspace", "{ws}", "--out", "{tmp}/x.rrd"],
     "--out must be an .mcap file"),
    (["export", "donkeycar", "drive", "--workspace", "{ws}", "--out", "{tmp}/t", "--models",
      "m"], "export donkeycar carries no predictions"),
    (["export", "donkeycar", "drive", "--workspace", "{ws}", "--out", "{ws}/runs"],
     "exists; a donkeycar export writes a new folder"),
    (["export", "mcap", "drive", "drive", "--workspace", "{ws}", "--out", "{tmp}/x.mcap"],
     "export mcap takes one RUN, not 2"),
    (["export", "mcap"], "export mcap needs a RUN"),
    (["export", "mcap", "{tmp}/bad.h5", "--out", "{tmp}/x.mcap"], "bad.h5"),
])
def test_export_errors_are_one_line(workspace, tmp_path, capsys, argv, message):
    (tmp_path / "bad.h5").write_bytes(b"not a run")
    argv = [a.format(ws=workspace, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not list(tmp_path.glob("x.*")) and not list(tmp_path.glob(".*partial"))


@pytest.mark.parametrize("fmt, out", [("mcap", "x.mcap"), ("donkeycar", "tub"), ("rrd", "x.rrd")])
def test_a_damaged_labels_sidecar_is_one_line(workspace, tmp_path, capsys, fmt, out):
    from multinet.labels import labels_path

    run = workspace / "runs" / "drive.h5"
    labels_path(run).write_text("{not json")
    assert main(["export", fmt, str(run), "--out", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "labels" in err and "Traceback" not in err
    assert not (tmp_path / out).exists() and not list(tmp_path.glob(".*partial"))


def test_times_before_the_epoch_are_refused_by_mcap(make_run, tmp_path, capsys):
    run = make_run(n=8, encoding="jpeg", timestamps=-1.0 + np.arange(8) / 30.0, name="neg.h5")
    assert main(["export", "mcap", str(run), "--out", str(tmp_path / "neg.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "neg.h5" in err and "before the epoch" in err
    assert not (tmp_path / "neg.mcap").exists() and not list(tmp_path.glob(".*partial"))


def test_a_damaged_export_is_refused_on_import_naming_the_file(workspace, tmp_path, capsys):
    out = tmp_path / "drive.mcap"
    assert main(["export", "mcap", "drive", "--workspace", str(workspace), "--out",
                 str(out)]) == 0
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    capsys.readouterr()
    assert main(["import", "rosbag", str(cut), "--out", str(tmp_path / "back")]) == 2
    err = capsys.readouterr().err.strip()
    assert str(cut) in err and "\n" not in err and "Traceback" not in err


def test_export_help_lists_the_formats():
    done = subprocess.run([sys.executable, "-m", "viewer.cli", "export", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "rrd, mcap, donkeycar" in done.stdout
