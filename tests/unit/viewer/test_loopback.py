"""One loopback rule (viewer/loopback.py) and one 429 mapping, asked by the API, the Rerun routes
and viser's guard alike: no other module of the app keeps its own list of loopback names."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from viewer.loopback import is_loopback, is_loopback_host_header, loopback_origins, trusted_hosts
from viewer.viser_guard import PortGuard

VIEWER = Path(__file__).resolve().parents[3] / "viewer"


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "LOCALHOST", "::1", "[::1]"])
def test_loopback_names(host: str) -> None:
    assert is_loopback(host)


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "", "evil.example", "127.0.0.1.evil.example",
                                  "localhost.evil.example"])
def test_other_names_are_not_loopback(host: str) -> None:
    assert not is_loopback(host)


@pytest.mark.parametrize(("header", "ok"), [
    ("127.0.0.1:8000", True), ("localhost", True), ("[::1]:9", True), ("[::1", False),
    ("evil.example:8000", False), ("127.0.0.1@evil.example", False), ("", False),
])
def test_host_headers(header: str, ok: bool) -> None:
    assert is_loopback_host_header(header) is ok


def test_the_three_users_agree() -> None:
    """The API's trusted hosts, viser's guard and the page origins come from one list."""
    assert set(trusted_hosts()) == {"127.0.0.1", "localhost", "::1", "[::1]"}
    guard = PortGuard.for_server("127.0.0.1")
    for host in ("127.0.0.1:1", "localhost:1", "[::1]:1"):
        assert guard.refusal({"Host": host}) is None
    assert "loopback names only" in guard.refusal({"Host": "evil.example:1"})
    assert loopback_origins(8) == ("http://127.0.0.1:8", "http://localhost:8", "http://[::1]:8")


def test_no_module_keeps_its_own_list_of_loopback_names() -> None:
    own = []
    for path in sorted(VIEWER.rglob("*.py")):
        if path.name == "loopback.py":
            continue
        text = path.read_text()
        if re.search(r"""["'](localhost|::1|\[::1\])["']""", text):
            own.append(path.relative_to(VIEWER).as_posix())
    assert own == [], f"loopback names spelled outside viewer/loopback.py: {own}"


def test_queue_full_is_mapped_to_429_in_one_place() -> None:
    users = [p.relative_to(VIEWER).as_posix() for p in sorted(VIEWER.rglob("*.py"))
             if "QueueFullError" in p.read_text()]
    assert sorted(users) == ["app.py", "jobs.py"], users
