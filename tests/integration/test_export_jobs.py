"""`export mcap` and `export donkeycar` as jobs of the real server: the format named in `run`,
the output inside the workspace, read back by the peers' readers."""

from __future__ import annotations

import json
from pathlib import Path

import httpx

from tests.integration.test_jobs import start, wait_for


def run_job(client: httpx.Client, params: dict) -> dict:
    job = wait_for(client, start(client, "export", params)["id"], ("succeeded", "failed"), 240)
    assert job["state"] == "succeeded", client.get(f"/api/v1/jobs/{job['id']}/log").text
    return job


def test_mcap_and_tub_exports_as_jobs(client: httpx.Client, workspace: Path) -> None:
    from mcap.reader import make_reader

    job = run_job(client, {"run": ["mcap", "expert"], "out": "exports/expert.mcap"})
    assert job["result"]["format"] == "mcap"
    with open(workspace / "exports" / "expert.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.topic for c in summary.channels.values()}
    assert {"/camera/left/image/compressed", "/controls", "/mode/operation"} <= topics
    run_job(client, {"run": ["donkeycar", "expert"], "out": "exports/expert_tub"})
    manifest = (workspace / "exports" / "expert_tub" / "manifest.json").read_text().splitlines()
    assert json.loads(manifest[0])[0] == "cam/image_array"


def test_an_export_job_out_of_the_workspace_is_422(client: httpx.Client) -> None:
    r = client.post("/api/v1/jobs", json={"kind": "export", "params": {
        "run": ["mcap", "expert"], "out": "/tmp/elsewhere.mcap"}})
    assert r.status_code == 422 and "outside the workspace" in r.text
