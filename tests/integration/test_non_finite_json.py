"""`NaN`, `Infinity` and `1e400` in a JSON body: a 422 with a reason on every route, never a 500
or a reset (issue 25: Python's JSON parser reads them as floats; an int field's refusal then
echoed `inf` into a 422 that JSON cannot encode, a 500, and the next request on the same
connection was reset). One rule (viewer/schemas.py's BodyIn) covers every request model."""

from __future__ import annotations

import json

import pytest

# (route, a body whose one number is a placeholder X, the field that must be named)
ROUTES = [
    ("/api/v1/runs/expert/labels/edits", '{"start": 0, "stop": X, "mode": "follow", '
     '"version": 0}', "stop"),
    ("/api/v1/runs/expert/labels/exclusions", '{"start": X, "stop": 5, "version": 0}', "start"),
    ("/api/v1/runs/expert/labels/reviews", '{"start": 0, "stop": 5, "version": X}', "version"),
    ("/api/v1/runs/expert/labels/undo", '{"version": X}', "version"),
    ("/api/v1/views/select", '{"run": "expert", "frame": X}', "frame"),
    ("/api/v1/drive", '{"max_seconds": X}', "max_seconds"),
    ("/api/v1/drive/retrain", '{"model": "multinet_test", "epochs": X}', "epochs"),
    ("/api/v1/jobs", '{"kind": "sample", "params": {"minutes": X}}', "params.minutes"),
    ("/api/v1/jobs", '{"kind": "sample", "params": {"minutes": [1, X]}}', "params.minutes"),
]
NON_FINITE = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400"]


@pytest.mark.parametrize("number", NON_FINITE)
@pytest.mark.parametrize(("route", "body", "field"), ROUTES,
                         ids=[f"{r[0]}:{r[2]}{k}" for k, r in enumerate(ROUTES)])
def test_a_non_finite_number_is_a_422_naming_its_field(client, route: str, body: str,
                                                       field: str, number: str) -> None:
    text = body.replace("X", number)
    r = client.post(route, content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422, (r.status_code, r.text)
    detail = r.json()["detail"]  # a JSON body, so the reason is readable
    assert field in detail and "finite" in detail, detail
    json.loads(r.text, parse_constant=lambda c: pytest.fail(f"{c} in the answer"))
    assert client.get("/api/v1/health").status_code == 200  # same connection: no reset
