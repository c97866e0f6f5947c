"""No site may frame the workbench, in real Chromium: a page served on another 127.0.0.1 port
that frames it gets Chromium's error page instead of ours, while our own page still frames the
Rerun host page. The headers themselves are tested in tests/integration/test_framing.py, whose
server and attacker this test uses; it lives here to share the session's one Chromium (a second
Playwright in the same process cannot start while the browser tests' one runs)."""

from __future__ import annotations

from tests.browser.conftest import new_context
from tests.integration import test_framing as framing
from tests.integration.conftest import Server

frame_server, attacker = framing.frame_server, framing.attacker  # its fixtures, shared


def test_chromium_on_another_port_cannot_frame_the_workbench(
    frame_server: Server, attacker: str, browser  # noqa: ANN001 - the session's Chromium
) -> None:
    context = new_context(browser)
    try:
        _check(context.new_page(), frame_server, attacker)
    finally:
        context.close()


def _check(page, frame_server: Server, attacker: str) -> None:  # noqa: ANN001 - a Page
    page.goto(f"{attacker}/", wait_until="load", timeout=60_000)
    page.wait_for_timeout(1500)  # the frame's navigation settles (refused or not)
    frames = [f.url for f in page.frames[1:]]
    assert frames, "the attacker's page made no frame"
    assert not framing._frame_reached(page, frame_server.url), frames
    # our own page frames the Rerun host page (same origin): that one still loads
    page.goto(f"{frame_server.url}/", wait_until="load", timeout=60_000)
    page.evaluate("""() => { const f = document.createElement('iframe');
                             f.src = '/rerun/'; document.body.append(f); }""")
    page.wait_for_function(
        """() => { const f = document.querySelector('iframe[src="/rerun/"]');
                   return f && f.contentDocument
                     && f.contentDocument.querySelector('[data-rerun-note]') !== null; }""",
        timeout=60_000,
    )
