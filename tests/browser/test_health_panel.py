"""The Health tab in real Chromium: it lists the planted flicker, and its link opens the run at
the finding's frames with them selected; the runs list filters through the server; a model
trained before a label edit says so in Compare's list."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect

from multinet.checkpoints import read_meta, save_checkpoint
from multinet.nets import NetConfig, build_net
from multinet.provenance import snapshot
from tests.browser.conftest import Server, fresh_copy, open_page, screenshot, serving
from tests.health_runs import flicker_run


@pytest.fixture(scope="module")
def server(workspace_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """The browser workspace plus a run with planted flicker and a model that recorded the
    labels of sidewalk_001 as they are now (the test then edits them)."""
    folder = fresh_copy(workspace_template, tmp_path_factory, "health-browser")
    flicker_run(folder / "runs" / "planted.h5", size=(94, 168))
    meta = read_meta(folder / "models" / "multinet_s0.safetensors")
    save_checkpoint(folder / "models" / "recorded.safetensors", build_net(NetConfig()),
                    {**meta, "provenance": snapshot([folder / "runs" / "sidewalk_001.h5"])})
    with serving(folder) as s:
        yield s


def test_health_panel_lists_findings_and_jumps_to_one(page, server: Server) -> None:  # noqa: ANN001
    open_page(page, server)
    page.click("[role=tab][data-tab='health']")
    page.wait_for_selector("#tab-health[data-loaded='true']")
    link = page.locator("a[data-finding='flicker'][data-finding-run='planted']")
    expect(link).to_have_count(1)
    expect(link).to_have_attribute("data-start", "400")
    expect(page.locator("[data-health-summary]")).to_contain_text("label flicker")
    screenshot(page, "health-panel")
    link.click()
    page.wait_for_selector("body[data-run='planted']")
    page.wait_for_selector("#moment[data-shown-frame='400'][data-exact='true']")
    expect(page.locator("[data-selection]")).to_contain_text("400")


def test_runs_filter_and_search_ask_the_server(page, server: Server) -> None:  # noqa: ANN001
    open_page(page, server)
    rows = page.locator("[data-runs] li[data-run]")
    expect(rows).to_have_count(3)
    expect(page.locator("[data-runs] img.run-thumb")).to_have_count(3)
    page.fill("[data-run-filter] input[name='q']", "planted")
    expect(rows).to_have_count(1)
    expect(page.locator("[data-runs-count]")).to_have_text("1 of 3")
    page.fill("[data-run-filter] input[name='q']", "")
    expect(rows).to_have_count(3)
    page.select_option("[data-run-filter] select[name='autonomy']", "expert")
    expect(rows).to_have_count(2)
    page.select_option("[data-run-filter] select[name='sort']", "duration:desc")
    expect(rows.first).to_have_attribute("data-run", "planted")


def test_a_model_is_stale_after_its_runs_are_relabelled(page, server: Server) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_001&frame=10")
    page.click("[role=tab][data-tab='compare']")
    stale = page.locator(".model-choice[data-model='recorded'] [data-stale]")
    expect(page.locator(".model-choice[data-model='recorded']")).to_be_visible()
    expect(stale).to_have_count(0)
    with server.api() as api:
        version = api.get("/runs/sidewalk_001/labels").json()["version"]
        r = api.post("/runs/sidewalk_001/labels/edits",
                     json={"start": 0, "stop": 30, "mode": "furtive", "version": version})
        assert r.status_code == 200, r.text
    page.reload()
    page.wait_for_selector("body[data-ready='true']")
    page.click("[role=tab][data-tab='compare']")
    expect(stale).to_have_text("labels changed since training")
    with server.api() as api:
        api.post("/runs/sidewalk_001/labels/undo", json={"version": version + 1})
