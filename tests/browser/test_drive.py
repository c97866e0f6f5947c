"""The live drive in real Chromium against a real server: start a drive in the Drive tab, hold
Space for a second to take over, release, switch the mode, stop, and find a valid run whose
operation modes show that correction; a second tab only watches; closing the steering tab
mid-drive ends the drive cleanly (its run valid) and the server stays healthy.

Every wait is on DOM state (data- attributes the Drive tab sets) or the API, never on sleeps.
This module has its own server: its drives add runs, which the journey test counts.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from multinet.modes import OperationMode
from multinet.runs import Run
from multinet.validate import validate
from tests.browser.conftest import Server, fresh_copy, new_context, open_page, screenshot, serving
from tests.browser.drive_page import DRIVE, MODEL, start_drive


@pytest.fixture(scope="module")
def server(workspace_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(fresh_copy(workspace_template, tmp_path_factory, "browser-drive")) as s:
        yield s  # drives add runs: a workspace of its own


def frame_now(page) -> int:  # noqa: ANN001
    return int(page.get_attribute(DRIVE, "data-frame"))


def run_path(server: Server, name: str) -> Path:
    return server.workspace / "runs" / Path(*name.split("--")).with_suffix(".h5")


def test_take_over_for_a_second_and_find_the_correction_in_the_run(page, server: Server) -> None:
    open_page(page, server)
    start_drive(page)
    page.wait_for_selector(f"{DRIVE}[data-operation='autonomous']")
    page.keyboard.down(" ")
    page.wait_for_selector(f"{DRIVE}[data-operation='correctional']")
    start = frame_now(page)
    # hold for a second of driving: 30 frames at 30 Hz
    frame_js = f"Number(document.querySelector('{DRIVE}').dataset.frame)"
    page.wait_for_function(f"{frame_js} >= {start + 30}")
    screenshot(page, "drive-01-takeover")
    page.keyboard.up(" ")
    latency_ms = float(page.get_attribute(DRIVE, "data-latency-ms"))
    page.wait_for_selector(f"{DRIVE}[data-operation='autonomous']", timeout=60_000)
    page.click("[data-drive-mode='furtive']")
    page.wait_for_selector(f"{DRIVE}[data-drive-mode='furtive']")
    page.click("[data-drive-stop]")
    link = page.wait_for_selector("[data-drive-run]")
    name = link.get_attribute("data-drive-run")
    assert page.get_attribute(DRIVE, "data-drive-state") == "ended"
    page.wait_for_selector(f"li[data-run='{name}']")  # the runs list has it
    print(f"\nkey press -> correctional frame seen in the page: {latency_ms:.1f} ms")
    # measured in the page, and a number; the goal (<= 100 ms) is benchmarks/live_drive_bench.py's
    assert latency_ms > 0

    with server.api() as api:
        detail = api.get(f"/runs/{name}").json()
    corrections = [s for s in detail["operation_segments"] if s["mode"] == "correctional"]
    person = [s for s in corrections if s["stop"] - s["start"] >= 25]
    assert person, f"no correction of about a second in {detail['operation_segments']}"
    assert any(s["mode"] == "furtive" for s in detail["behavioral_segments"])
    path = run_path(server, name)
    assert validate(path) == []
    with Run(path) as run:
        takeovers = run.attrs["takeovers"]
        assert any(t["reason"] == "person took over" for t in takeovers)
        first = person[0]["start"]
        assert int(run.operation[first]) == OperationMode.CORRECTIONAL
        assert run.attrs["drive"] == f"live:{MODEL}"


def test_a_second_tab_only_watches_and_closing_the_steering_tab_ends_the_drive(
        browser, server: Server) -> None:  # noqa: ANN001
    steering = new_context(browser, viewport={"width": 1280, "height": 800})
    watching = new_context(browser, viewport={"width": 1280, "height": 800})
    try:
        page = steering.new_page()
        open_page(page, server)
        start_drive(page)
        other = watching.new_page()
        other.goto(server.url)  # a page opened during a drive shows it large: no moment to wait on
        other.wait_for_selector("body[data-ready='true']")
        other.click("[role=tab][data-tab=drive]")
        other.wait_for_selector(f"{DRIVE}[data-drive-role='viewer'][data-frame]")
        assert other.is_disabled("[data-drive-stop]")
        with server.api() as api:
            assert api.post("/drive", json={"model": MODEL}).status_code == 409
            name = api.get("/drive").json()["name"]
            page.close()  # mid-drive, without stopping
            deadline = time.monotonic() + 30
            status = api.get("/drive").json()
            while status["state"] != "ended" and time.monotonic() < deadline:
                time.sleep(0.1)
                status = api.get("/drive").json()
            assert status["state"] == "ended" and status["name"] == name
            assert "closed" in status["reason"]
            assert api.get("/health").status_code == 200
            assert validate(run_path(server, status["run_name"])) == []
        other.wait_for_selector(f"{DRIVE}[data-drive-state='ended']")
    finally:
        steering.close()
        watching.close()


def test_the_live_viser_view_shows_the_scene_at_1280_px(page, server: Server) -> None:  # noqa: ANN001
    """At 1280 px the Drive column is ~320 px: viser laid out for that width showed only its
    own panel. The pane renders it at twice the width (a desktop layout, panel minimized)."""
    received: list[int] = []

    def on_socket(ws) -> None:  # noqa: ANN001 - playwright WebSocket
        if "/drive/ws" not in ws.url:  # viser's own socket, from its iframe
            ws.on("framereceived", lambda _: received.append(1))

    page.on("websocket", on_socket)
    # Rerun's 43 MB viewer is not what this test is about: its pane (our /rerun/ page, on the
    # API's own port since Rerun opens no port of its own) gets a blank page
    page.route(f"{server.url}/rerun/**", lambda route: route.fulfill(
        content_type="text/html", body="<!doctype html><title>not loaded here</title>"))
    open_page(page, server)
    start_drive(page)
    page.click("[data-drive-views] summary")
    frame = page.wait_for_selector("[data-drive-view-pane='viser'] iframe")
    frame.scroll_into_view_if_needed()  # Chromium pauses frames nobody sees
    shown = page.evaluate("f => [f.clientWidth, f.getBoundingClientRect().width]", frame)
    assert shown[0] >= 576 and shown[1] <= shown[0] / 1.9, shown  # laid out wide, shown small
    viser = frame.content_frame()
    viser.wait_for_selector("canvas")
    deadline = time.monotonic() + 30
    while not received:
        assert time.monotonic() < deadline, "viser's client got no scene"
        page.wait_for_timeout(100)
    # the desktop layout, whose control panel the server minimized: the scene is what shows
    viser.wait_for_selector("text=Save Canvas", state="hidden", timeout=30_000)
    page.click("[data-drive-stop]")
    page.wait_for_selector("[data-drive-run]")
