"""No request reaches a file outside the workspace: `..`, encoded forms, absolute paths,
symlinks pointing out, and job options naming outside paths are all refused."""

from __future__ import annotations

import os

import httpx
import pytest

from tests.integration.conftest import write_run

ATTEMPTS = [
    "/api/v1/runs/..%2Fsecret/frames/0",
    "/api/v1/runs/%2e%2e/frames/0",
    "/api/v1/runs/%252e%252e%252fsecret",
    "/api/v1/runs/..",
    "/api/v1/runs/.hidden",
    "/api/v1/runs/%2Fetc%2Fpasswd",
    "/api/v1/results/exp1/..%2F..%2Fsecret.txt",
    "/api/v1/results/..%2F..%2Fsecret.txt/x",
    "/api/v1/results/exp1/%2e%2e%2f%2e%2e%2fsecret.txt",
    "/api/v1/results/%2e%2e/secret.txt",
    "/api/v1/results/exp1/%00summary.json",
    "/api/v1/recordings/..%2Fsecret.txt",
    "/api/v1/recordings/%2Fetc%2Fpasswd",
    "/api/v1/recordings/..%5C..%5Csecret.rrd",
    "/../secret.txt",
    "/%2e%2e/secret.txt",
    "/..%2Fsecret.txt",
]


@pytest.mark.parametrize("path", ATTEMPTS)
def test_traversal_refused(server, path):
    # a raw request: httpx would otherwise normalise some of these paths before sending
    with httpx.Client(base_url=server.url) as c:
        r = c.send(c.build_request("GET", httpx.URL(server.url, raw_path=path.encode())))
    assert r.status_code in (400, 404, 422), (path, r.status_code)
    assert b"outside the served folders" not in r.content
    assert b"root:" not in r.content


def test_symlinks_out_are_not_served(client, workspace, tmp_path):
    outside = write_run(tmp_path / "elsewhere.h5", n=10)
    (tmp_path / "secret.json").write_text('{"secret": 1}')
    links = [
        (workspace / "runs" / "linked.h5", outside),
        (workspace / "results" / "exp1" / "leak.json", tmp_path / "secret.json"),
        (workspace / "results" / "outside", tmp_path),
        (workspace / "recordings" / "leak.rrd", tmp_path / "secret.json"),
    ]
    for link, target in links:
        os.symlink(target, link)
    try:
        assert "linked" not in {r["name"] for r in client.get("/api/v1/runs").json()}
        assert client.get("/api/v1/runs/linked").status_code == 404
        assert client.get("/api/v1/runs/linked/frames/0").status_code == 404
        assert client.get("/api/v1/results/exp1/leak.json").status_code == 404
        assert client.get("/api/v1/results/outside/secret.json").status_code == 404
        results = {r["name"]: r for r in client.get("/api/v1/results").json()}
        assert "outside" not in results
        assert "leak.json" not in {f["name"] for f in results["exp1"]["files"]}
        assert client.get("/api/v1/recordings/leak.rrd").status_code == 404
        assert "leak.rrd" not in {r["name"] for r in client.get("/api/v1/recordings").json()}
    finally:
        for link, _ in links:
            link.unlink()


@pytest.mark.parametrize("out", ["/tmp/escape", "../escape", "runs/../../escape"])
def test_job_paths_outside_are_refused(client, out):
    r = client.post("/api/v1/jobs", json={"kind": "validate", "params": {"paths": [out]}})
    assert r.status_code == 422 and "workspace" in r.json()["detail"], r.text


def test_result_files_are_served_inside(client):
    results = {r["name"]: r for r in client.get("/api/v1/results").json()}
    assert {f["name"] for f in results["exp1"]["files"]} == {"summary.json", "losses.csv"}
    r = client.get("/api/v1/results/exp1/summary.json")
    assert r.status_code == 200 and r.json() == {"delta_loss_percent": 12.5}
    assert r.headers["content-type"].startswith("application/json")
    assert (
        client.get("/api/v1/results/exp1/losses.csv").headers["content-type"].startswith("text/csv")
    )
    assert client.get("/api/v1/results/exp1/nope.json").status_code == 404
    assert client.get("/api/v1/results/nope/summary.json").status_code == 404


def test_foreign_host_header_refused(server):
    """A page that rebinds its DNS name to 127.0.0.1 cannot talk to the server."""
    r = httpx.get(f"{server.url}/api/v1/health", headers={"Host": "evil.example"})
    assert r.status_code == 400
