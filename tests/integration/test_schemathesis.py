"""Property-based fuzzing of the whole API from its own OpenAPI spec (schemathesis + hypothesis):
whatever the request, the server answers without a 5xx and as its spec says.

Job creation and export are left out: every valid example would start a real child process.
tests/integration/test_jobs.py covers them with chosen inputs.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error, response_schema_conformance

from tests.integration.conftest import Server, make_workspace, start_server, stop_server


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A server of its own: fuzzed label edits must not change the other tests' runs."""
    workspace = make_workspace(tmp_path_factory.mktemp("fuzz_workspace"))
    s = start_server(workspace, "--no-rerun", "--no-viser")
    yield s
    stop_server(s.proc)


@pytest.fixture(scope="module")
def api_schema(fuzz_server: Server):
    schema = schemathesis.openapi.from_url(f"{fuzz_server.url}/api/v1/openapi.json")
    # valid and invalid inputs both: invalid ones must be refused with a 4xx, never a 5xx
    schema.config.generation.update(modes=list(schemathesis.GenerationMode))
    return schema.exclude(method="POST", path_regex=r"^/api/v1/(jobs|recordings)$")


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_never_fails(case, fuzz_server: Server) -> None:
    case.call_and_validate(
        base_url=fuzz_server.url, checks=[not_a_server_error, response_schema_conformance]
    )
