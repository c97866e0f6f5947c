"""Caches carry a digest of what they were computed from: a copied workspace whose `.cache/` was
computed from other bytes (the same names, sizes and times) is recomputed. Through real servers.

The attack (issue 25, item 10): prediction and int8 caches keyed by name, size and mtime travel
inside a copied workspace and were used as they were, so the page showed predictions the model
on disk does not make.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import httpx
import numpy as np
import torch

from multinet.checkpoints import save_checkpoint
from multinet.nets import NetConfig, build_net
from multinet.runs import Run
from tests.hostile_files import write_plain
from tests.integration.conftest import make_workspace, start_server, stop_server

MODEL = "multinet_test"


def _predictions(url: str, run: str = "expert") -> np.ndarray:
    with httpx.Client(base_url=f"{url}/api/v1", timeout=60) as api:
        deadline = time.monotonic() + 300
        while (r := api.get(f"/runs/{run}/predictions", params={"model": MODEL})
               ).status_code == 202:
            assert time.monotonic() < deadline, r.text
            time.sleep(0.2)
        assert r.status_code == 200, r.text
        return np.array(r.json()["values"], dtype=np.float64)


def _other_weights(path: Path) -> None:
    """The same kind of checkpoint with other weights: the same size to the byte, and the
    original's mtime put back, as `cp -p` or tar would keep it."""
    st = path.stat()
    torch.manual_seed(1)
    save_checkpoint(path, build_net(NetConfig(kind="multinet")),
                    {"kind": "multinet", "modes": ["direct", "follow", "furtive"], "epoch": 3,
                     "metrics": {"val_loss": 0.25}})
    assert path.stat().st_size == st.st_size
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def test_a_prediction_cache_of_other_checkpoint_bytes_is_not_used(tmp_path: Path) -> None:
    first = make_workspace(tmp_path / "first")
    server = start_server(first, "--no-rerun", "--no-viser")
    try:
        cached = _predictions(server.url)
    finally:
        stop_server(server.proc)
    assert any((first / ".cache" / "predictions").rglob("*.npy"))
    copy = tmp_path / "copy"
    shutil.copytree(first, copy)  # .cache/ travels with it
    _other_weights(copy / "models" / f"{MODEL}.safetensors")
    server = start_server(copy, "--no-rerun", "--no-viser")
    try:
        now = _predictions(server.url)
    finally:
        stop_server(server.proc)
    assert now.shape == cached.shape
    assert not np.allclose(np.nan_to_num(now), np.nan_to_num(cached)), \
        "the copied cache of the other weights was served"


def test_a_run_with_the_same_id_and_other_frames_has_another_digest(tmp_path: Path) -> None:
    """Run ids are the author's to choose; the digest that keys caches is over the bytes."""
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    a = write_plain(tmp_path / "a" / "same.h5", n=5)
    b = write_plain(tmp_path / "b" / "same.h5", n=5,
                    edit=lambda f, _: f["control/steer"].__setitem__(slice(None), 0.25))
    with Run(a) as ra, Run(b) as rb:
        assert ra.run_id == rb.run_id
        assert a.stat().st_size == b.stat().st_size
        assert ra.content_digest != rb.content_digest
    with Run(a) as again:
        assert again.content_digest == Run(a).content_digest  # stable across opens


def test_a_run_validate_rejects_does_not_list_as_readable(tmp_path: Path) -> None:
    """NaN steering, timestamps that go back, a mode index past the names: `validate` rejects
    each, and `GET /runs` lists each with its reason (one check, multinet/run_layout.py)."""
    import subprocess
    import sys

    ws = make_workspace(tmp_path / "ws")
    bad = {
        "nan_steer": ("control/steer", np.array([0.5, np.nan, 0.5], np.float32), "NaN"),
        "backwards": ("camera/timestamp", np.array([0.0, 0.2, 0.1]), "not strictly increasing"),
        "mode_past": ("mode/behavioral", np.array([0, 7, 0], np.uint8), "mode index >= 3"),
    }
    for name, (key, values, _) in bad.items():
        def edit(f, _folder, key=key, values=values):  # noqa: ANN001 - h5py File, Path
            del f[key]
            f[key] = values
            if key == "mode/behavioral":
                f[key].attrs["names"] = '["direct", "follow", "furtive"]'
        write_plain(ws / "runs" / f"{name}.h5", n=3, edit=edit)
    server = start_server(ws, "--no-rerun", "--no-viser")
    try:
        listed = {r["name"]: r for r in httpx.get(f"{server.url}/api/v1/runs", timeout=60).json()}
    finally:
        stop_server(server.proc)
    for name, (_, _, reason) in bad.items():
        done = subprocess.run([sys.executable, "-m", "viewer.cli", "validate",
                               str(ws / "runs" / f"{name}.h5")], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 2 and reason in done.stdout + done.stderr, done
        assert listed[name].get("error"), listed[name]
        assert reason in listed[name]["error"], listed[name]
    assert not listed["expert"].get("error")
