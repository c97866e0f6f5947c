"""Correct next and saliency in real Chromium against a real server: the queue tab lists the
server's ranking, a click jumps the playhead to the moment, "mark reviewed" takes it out of the
queue (and into the labels sidecar), undo brings it back; the saliency overlay is drawn on the
four frames with the server's shares."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect

from multinet.labels import load_labels
from multinet.runs import Run
from tests.browser.conftest import (
    Server,
    _need_chromium,
    fresh_copy,
    screenshot,
    serving,
    watched_page,
)

RUN = "sidewalk_001"
MODELS = ["multinet_s0", "mtl_s0"]


@pytest.fixture(scope="module")
def queue_server(workspace_template: Path, tmp_path_factory: pytest.TempPathFactory
                 ) -> Iterator[Server]:
    _need_chromium()
    folder = fresh_copy(workspace_template, tmp_path_factory, "queue")  # review marks stay here
    with serving(folder, "--no-rerun", "--no-viser") as server:
        yield server


@pytest.fixture
def queue_page(browser, queue_server: Server) -> Iterator[object]:  # noqa: ANN001
    yield from watched_page(browser, queue_server)


def api_queue(server: Server) -> dict:
    deadline = time.monotonic() + 120
    with server.api() as api:
        while (r := api.get(f"/runs/{RUN}/review-queue",
                            params={"models": ",".join(MODELS), "limit": 10})).status_code == 202:
            assert time.monotonic() < deadline, r.text
            time.sleep(0.3)
    assert r.status_code == 200, r.text
    return r.json()


def page_frames(page) -> list[int]:  # noqa: ANN001
    return [int(f) for f in page.eval_on_selector_all(
        "[data-queue-list] li", "lis => lis.map(li => li.dataset.queueFrame)")]


def test_the_queue_jumps_marks_reviewed_and_undoes(queue_page, queue_server: Server) -> None:
    page = queue_page
    page.goto(f"{queue_server.url}/?run={RUN}&frame=0&models={','.join(MODELS)}")
    page.wait_for_selector("body[data-ready='true']")
    page.click("[role=tab][data-tab='queue']")
    page.wait_for_selector("#tab-queue[data-queue='ready'] [data-queue-list] li")
    expected = [e["frame"] for e in api_queue(queue_server)["entries"]]
    assert len(expected) >= 3 and page_frames(page) == expected

    second = expected[1]
    page.click(f"button[data-queue-jump='{second}']")
    page.wait_for_selector(f"#moment[data-shown-frame='{second}']")
    page.wait_for_function(f"location.search.includes('frame={second}')")
    page.locator("#tab-queue").scroll_into_view_if_needed()
    screenshot(page, "30-correct-next")

    top = expected[0]
    page.click(f"button[data-queue-reviewed='{top}']")
    page.wait_for_function(
        f"document.querySelector('[data-queue-list] li')?.dataset.queueFrame === '{second}'")
    assert top not in page_frames(page)
    expect(page.locator("[data-queue-status]")).to_contain_text("1 reviewed")
    with Run(queue_server.workspace / "runs" / f"{RUN}.h5") as run:
        assert load_labels(run).reviewed()[top]

    page.click("button[data-queue-undo]")
    page.wait_for_function(
        f"document.querySelector('[data-queue-list] li')?.dataset.queueFrame === '{top}'")
    assert page_frames(page) == expected
    with Run(queue_server.workspace / "runs" / f"{RUN}.h5") as run:
        assert not load_labels(run).reviewed().any()


def test_the_saliency_overlay_is_drawn_on_the_frames(queue_page, queue_server: Server) -> None:
    page = queue_page
    page.goto(f"{queue_server.url}/?run={RUN}&frame=120&models={','.join(MODELS)}")
    page.wait_for_selector("body[data-ready='true']")
    page.wait_for_selector("#moment[data-exact='true']")
    before = page.eval_on_selector("canvas[data-view='left-now']", "c => c.toDataURL()")
    page.check("[data-saliency-on]")
    page.wait_for_selector("#moment [data-saliency][data-saliency='shown']")
    expect(page.locator("[data-saliency-status]")).to_contain_text("share: left t−1")
    page.wait_for_function(
        f"document.querySelector(\"canvas[data-view='left-now']\").toDataURL() !== {before!r}")
    page.select_option("select[data-saliency-mode]", "furtive")
    page.wait_for_selector("#moment [data-saliency][data-saliency='shown']")
    expect(page.locator("[data-saliency-status]")).to_contain_text("under furtive")
    page.fill("[data-saliency-opacity]", "100")
    boxes = page.evaluate("""() => Object.fromEntries(['#moment', '[data-saliency]', '.images']
      .map((s) => [s, document.querySelector(s).getBoundingClientRect().toJSON()]))""")
    assert boxes["[data-saliency]"]["bottom"] <= boxes["#moment"]["bottom"] + 1, boxes  # in view
    screenshot(page, "31-saliency")


def test_the_drive_gauge_draws_the_servers_disagreement_and_counts_a_prompted_takeover(
        queue_page, queue_server: Server) -> None:
    page = queue_page
    drive = "#tab-drive"
    page.goto(queue_server.url)
    page.wait_for_selector("body[data-ready='true']")
    page.click("[role=tab][data-tab=drive]")
    page.wait_for_selector(f"[data-drive-model] option[value='{MODELS[0]}']", state="attached")
    page.select_option("[data-drive-model]", MODELS[0])
    page.select_option("[data-gauge-model]", MODELS[1])
    page.fill("[data-drive-form] [name=cue_threshold]", "1e-12")  # the cue is on at once
    page.click("[data-drive-start]")
    page.wait_for_selector(f"{drive}[data-drive-state='driving'][data-drive-role='controller']",
                           timeout=90_000)
    page.wait_for_selector("[data-gauge][data-cue='true']")
    value = float(page.get_attribute("[data-gauge]", "data-value"))
    assert value > 0
    expect(page.locator("[data-gauge-value]")).not_to_have_text("—")
    for camera in ("[data-drive-camera]", "[data-live-camera]"):  # the visual cue, on both
        outline = page.eval_on_selector(camera, "c => c.style.outline")
        assert "solid" in outline and ("229, 72, 77" in outline or "e5484d" in outline), outline
    screenshot(page, "32-drive-gauge")
    page.keyboard.down(" ")
    page.wait_for_selector(f"{drive}[data-operation='correctional']")
    page.keyboard.up(" ")
    page.click("[data-drive-stop]")
    page.wait_for_selector("[data-drive-run]")
    # the cue is on all along, so every takeover is prompted: the person's and any the safety
    # driver made while the drive ran (more, the longer a loaded machine took to stop it)
    result = page.locator("[data-drive-result]")
    expect(result).to_contain_text(re.compile(r"prompted takeovers (\d+) \(of \1\)"))
    assert int(re.search(r"prompted takeovers (\d+)", result.text_content()).group(1)) >= 1
