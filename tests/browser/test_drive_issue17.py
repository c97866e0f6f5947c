"""Issue 17, the live drive in real Chromium: bugs 7, 9, 10 and 11, and the large live view.

- the centre shows the live camera with the predicted path while driving, the run after;
- bug 9: a drive opens no port besides the API's and viser's (the server's listeners, read
  from the kernel, and every request the page makes);
- bug 7: a watching tab says it watches (once), Space does not play the run behind the drive,
  its form shows the watched drive's model and mode;
- bug 10: viser at 1280 px (and in the page's 615 px pane): the car clear of viser's panel,
  the labels of models that agree apart;
- bug 11: on a fresh page after a restart, DAgger's retrain is offered, fine-tunes the model
  that drove by default, and its job card gets the training curve and a summary.

One server for the module (its drives add runs); the bug 11 test restarts it on the same
workspace, so it runs last. Waits are on DOM state or the API, never sleeps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import psutil
import pytest

from tests.browser.conftest import (
    SCREENSHOTS,
    Server,
    _start,
    _stop,
    fresh_copy,
    new_context,
    open_page,
    screenshot,
    serving,
)
from tests.browser.drive_page import DRIVE, MODEL, start_drive
from viewer.viser_view import ViserScene


@pytest.fixture(scope="module")
def server(workspace_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    # the bug 11 test restarts it: `serving` stops the server running then
    with serving(fresh_copy(workspace_template, tmp_path_factory, "browser-drive17")) as s:
        yield s


def listening_ports(pid: int) -> set[int]:
    """The TCP ports the server process listens on, from the kernel's table."""
    proc = psutil.Process(pid)
    return {c.laddr.port for c in proc.net_connections("inet") if c.status == psutil.CONN_LISTEN}


def path_pixels(page, selector: str) -> int:  # noqa: ANN001
    """Pixels of a canvas painted in the driving model's colour (the predicted path)."""
    return page.evaluate("""([sel, model]) => {
      const c = document.querySelector(sel);
      const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      const probe = document.createElement('canvas').getContext('2d');
      const swatch = document.querySelector('.swatch.live-path');
      probe.fillStyle = window.getComputedStyle(swatch).backgroundColor;
      probe.fillRect(0, 0, 1, 1);
      const [r, g, b] = probe.getImageData(0, 0, 1, 1).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) {
        if (Math.abs(d[i] - r) + Math.abs(d[i + 1] - g) + Math.abs(d[i + 2] - b) < 30) n += 1;
      }
      return n;
    }""", [selector, MODEL])


def test_the_centre_shows_the_live_drive_and_no_port_opens_bug_9(page, server: Server) -> None:  # noqa: ANN001
    ports: set[int] = set()
    page.on("request", lambda r: ports.add(urlsplit(r.url).port or 80))
    page.on("websocket", lambda ws: ports.add(urlsplit(ws.url).port or 80))
    open_page(page, server)
    assert page.is_visible("#moment") and not page.is_visible("#live-view")
    start_drive(page)
    page.wait_for_selector("#live-view[data-frame]")
    assert page.is_visible("#live-view") and not page.is_visible("#moment")
    assert not page.is_visible("#plots")  # the recorded run's signals step aside too
    assert not page.is_visible("[data-drive-form]")  # the Drive tab shows the drive, not the form
    big = page.eval_on_selector("[data-live-camera]", "c => c.getBoundingClientRect().width")
    small = page.eval_on_selector("[data-drive-camera]", "c => c.getBoundingClientRect().width")
    assert big >= 600 and big > 1.8 * small, (big, small)
    title = page.text_content("[data-live-title]")
    assert MODEL in title and "direct" in title, title
    # the predicted path is drawn on the large camera (the same drawing as the small one)
    deadline = time.monotonic() + 20
    while path_pixels(page, "[data-live-camera]") < 50:
        assert time.monotonic() < deadline, "no predicted path on the large live camera"
        page.wait_for_timeout(100)
    screenshot(page, "drive-live-view-1280")
    page.set_viewport_size({"width": 1920, "height": 1080})  # large, and the timeline in view
    bottom = page.eval_on_selector("#timeline", "t => t.getBoundingClientRect().bottom")
    assert bottom <= 1080, bottom
    screenshot(page, "drive-live-view-1920")
    page.set_viewport_size({"width": 1280, "height": 800})
    bottom = page.eval_on_selector("#timeline", "t => t.getBoundingClientRect().bottom")
    assert bottom <= 800, bottom
    # bug 9: while the drive runs, the server listens on the API's port and viser's only,
    # and the page talks to nothing else
    api_port = urlsplit(server.url).port
    with server.api() as api:
        viser_port = urlsplit(api.get("/views").json()["viser"]["url"]).port
        rerun_url = api.get("/drive").json()["rerun_url"]
    assert listening_ports(server.proc.pid) <= {api_port, viser_port}
    assert rerun_url and urlsplit(rerun_url).port in (None, api_port), rerun_url
    # a second's takeover: a correction for the DAgger test
    page.keyboard.down(" ")
    page.wait_for_selector(f"{DRIVE}[data-operation='correctional']")
    start = int(page.get_attribute(DRIVE, "data-frame"))
    frame_js = f"Number(document.querySelector('{DRIVE}').dataset.frame)"
    page.wait_for_function(f"{frame_js} >= {start + 30}")
    page.keyboard.up(" ")
    page.click("[data-drive-stop]")
    page.wait_for_selector("[data-drive-run]")
    assert page.is_visible("#moment") and not page.is_visible("#live-view")
    assert listening_ports(server.proc.pid) <= {api_port, viser_port}
    assert ports <= {api_port}, ports  # the page itself only ever spoke to the API's port


def test_bug_7_a_watching_tab_says_so_space_does_not_play_and_its_form_shows_the_drive(
        browser, server: Server) -> None:  # noqa: ANN001
    steering = new_context(browser, viewport={"width": 1280, "height": 800})
    watching = new_context(browser, viewport={"width": 1280, "height": 800})
    try:
        page = steering.new_page()
        open_page(page, server)
        start_drive(page, mode="follow")
        other = watching.new_page()
        other.goto(server.url)  # a page opened during a drive shows it: no moment to wait on
        other.wait_for_selector("body[data-ready='true']")
        other.click("[role=tab][data-tab=drive]")
        other.wait_for_selector(f"{DRIVE}[data-drive-role='viewer'][data-frame]")
        role = other.text_content("span[data-drive-role]")
        assert role == "watching only: another tab started this drive and steers it", role
        hint = other.text_content("[data-drive-hint]")
        assert "only watches" in hint and "to take over;" not in hint, hint
        assert "to take over;" in page.text_content("[data-drive-hint]")
        # its form shows the drive being watched, not the form's defaults (hidden while it runs)
        assert not other.is_visible("[data-drive-form]")
        assert other.input_value("[data-drive-model]") == MODEL
        assert other.input_value("[data-drive-form] [name=mode]") == "follow"
        # the watcher sees the drive large too
        other.wait_for_selector("#live-view[data-frame]")
        # Space does nothing here: the recorded run behind the drive does not start playing
        other.keyboard.press(" ")  # once: a second press would toggle playback back
        other.wait_for_timeout(300)  # a playing run would have moved ~9 frames by now
        assert other.get_attribute("button[data-play]", "data-playing") != "true"
        assert other.get_attribute(DRIVE, "data-drive-role") == "viewer"
        page.click("[data-drive-stop]")
        page.wait_for_selector("[data-drive-run]")
        other.wait_for_selector(f"{DRIVE}[data-drive-state='ended']")
        other.wait_for_selector("#live-view", state="hidden")
    finally:
        steering.close()
        watching.close()


# ------------------------------------------------------------------------------ bug 10


def _rotation(wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = (float(v) for v in wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def project(camera, points: np.ndarray, width: int, height: int) -> np.ndarray:  # noqa: ANN001
    """World points -> pixels of viser's canvas, by the camera the browser reported
    (OpenCV axes: +z forward, +y down; `fov` vertical)."""
    r = _rotation(np.asarray(camera.wxyz))
    local = (np.asarray(points, dtype=np.float64) - np.asarray(camera.position)) @ r
    f = (height / 2) / math.tan(float(camera.fov) / 2)
    return np.column_stack([width / 2 + f * local[:, 0] / local[:, 2],
                            height / 2 + f * local[:, 1] / local[:, 2]])


@pytest.mark.parametrize("size", [(1280, 800), (615, 518)], ids=["1280px", "page-pane"])
def test_bug_10_viser_shows_the_car_clear_of_its_panel_and_labels_apart(
        browser, workspace_template: Path, size: tuple[int, int]) -> None:  # noqa: ANN001
    """Two models that agree draw one path: their labels must still not sit on one another.
    615 x 518 is the viser pane of the page's views at 1280 px."""
    width, height = size
    run = workspace_template / "runs" / "sidewalk_000.h5"
    frame, agree = 100, np.tile(np.r_[np.full(10, 0.55), np.full(10, 0.7)], (360, 1))
    context = new_context(browser, viewport={"width": width, "height": height})
    with ViserScene() as scene:
        scene.show_run(run, predictions={MODEL: agree, "mtl_s0": agree})
        scene.show_moment(frame)
        try:
            page = context.new_page()
            page.goto(scene.url)
            page.wait_for_selector("canvas")
            deadline = time.monotonic() + 30
            while not scene.server.get_clients():
                assert time.monotonic() < deadline, "viser's page did not connect"
                page.wait_for_timeout(100)
            scene.show_moment(frame)  # the page's camera follows the car
            (client,) = scene.server.get_clients().values()
            pose = scene._run.poses[frame]
            car = np.array([[pose[0], pose[1], 0.1]])
            deadline = time.monotonic() + 30
            while np.linalg.norm(np.asarray(client.camera.position)[:2] - pose[:2]) > 6:
                assert time.monotonic() < deadline, "the camera did not follow the car"
                page.wait_for_timeout(100)
            page.wait_for_timeout(500)  # the client reports its camera after moving
            panel = page.locator(".mantine-Paper-root", has_text="Connected").first
            page.locator("text=Connected").first.click()  # open viser's panel: its full size
            page.wait_for_timeout(500)
            box = panel.bounding_box()
            screenshot(page, f"viser-{width}x{height}")
            (u, v), = project(client.camera, car, width, height)
            assert 0 <= u <= width and 0 <= v <= height, (u, v)
            inside = (box["x"] <= u <= box["x"] + box["width"]
                      and box["y"] <= v <= box["y"] + box["height"])
            assert not inside, f"the car at {(u, v)} is under viser's panel {box}"
            nodes = scene.server.scene._handle_from_node_name  # what viser sends its page
            spots = [nodes[f"/moment/predicted/{m}/label"].position for m in (MODEL, "mtl_s0")]
            pixels = project(client.camera, np.array(spots), width, height)
            assert abs(pixels[0, 1] - pixels[1, 1]) >= 16, pixels  # a label is ~14 px tall
        finally:
            context.close()


# ------------------------------------------------------------------------------ bug 11


def test_bug_11_a_fresh_page_after_a_restart_retrains_by_fine_tuning_with_a_curve(
        browser, server: Server) -> None:  # noqa: ANN001
    with server.api() as api:
        if not api.get("/drive/corrections").json()["runs"]:
            pytest.fail("the live-view test drives with a takeover first; run the module whole")
    _stop(server.proc)
    again = _start(server.workspace)
    server.proc = again.proc  # the module fixture stops the server that runs now
    server.url = again.url
    context = new_context(browser, viewport={"width": 1280, "height": 800})
    try:
        page = context.new_page()
        open_page(page, server)
        page.click("[role=tab][data-tab=drive]")
        page.wait_for_selector("[data-drive-corrections-ready][data-runs]:not([data-runs='0'])")
        assert page.is_enabled("[data-drive-retrain-start]")
        assert page.input_value("[data-drive-retrain-model]") == MODEL  # the model that drove
        assert page.is_checked("[data-drive-retrain] [name=start][value=fine-tune]")
        page.fill("[data-drive-retrain] [name=epochs]", "2")
        page.fill("[data-drive-retrain] [name=moments_per_epoch]", "16")
        page.click("[data-drive-retrain-start]")
        card = page.wait_for_selector("[data-drive-jobs] .job-card")
        job_id = card.get_attribute("data-job")
        assert f"fine-tune {MODEL}" in card.text_content()
        page.wait_for_selector("[data-drive-jobs] .job-card[data-state='succeeded']",
                               timeout=240_000)
        page.wait_for_selector(f"[data-loss-curves='{job_id}'][data-epochs='2'] svg, "
                               f"[data-loss-curves='{job_id}'][data-epochs='2'] canvas")
        summary = page.wait_for_selector(f"[data-drive-job-summary='{job_id}'][data-epochs='2']")
        text = summary.text_content()
        assert "training loss" in text and "validation loss" in text, text
        assert f"fine-tune {MODEL}" in text, text
        screenshot(page, "drive-dagger-job-1280")
        card_shot = SCREENSHOTS / "drive-dagger-job-card.png"  # the card alone, to look at
        page.locator(f"[data-drive-jobs] .job-card[data-job='{job_id}']").screenshot(
            path=str(card_shot))
        with server.api() as api:
            job = api.get(f"/jobs/{job_id}").json()
        assert job["params"]["fine_tune"] == MODEL, job["params"]
    finally:
        context.close()
