"""The Import tab's path routes take any text a person (or a fuzzer) types: a name the system
refuses (too long, too deep) is a 422 with a reason, never a 500 (schemathesis found the 500)."""

from __future__ import annotations

import httpx
import pytest

# within the routes' 1024 characters, past the system's 255 a name: os.stat raises, not answers
TOO_LONG, LONG_FOLDER = "0" * 1000, "~/" + "x" * 300 + "/"


@pytest.mark.parametrize("path", [TOO_LONG, LONG_FOLDER, LONG_FOLDER + "run.h5"])
def test_a_preview_of_a_path_the_system_refuses_is_a_422(client: httpx.Client, path: str) -> None:
    r = client.get("/api/v1/import/preview", params={"path": path})
    assert r.status_code == 422, (r.status_code, r.text[:200])
    assert r.json()["detail"]


def test_completion_in_a_folder_the_system_refuses_is_a_422(client: httpx.Client) -> None:
    r = client.get("/api/v1/import/browse", params={"path": LONG_FOLDER + "b"})
    assert r.status_code == 422, (r.status_code, r.text[:200])
    assert "not a path here" in r.json()["detail"]
