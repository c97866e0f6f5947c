"""Resizable panes (issue 27): in real Chromium against a real server, dragging the edge of the
runs column and the bar above the plots resizes them, the Rerun and viser views move into a
column beside the images, and the layout is the same after a reload in this browser; a
double-click on a handle puts it back."""

from __future__ import annotations

import json

from playwright.sync_api import expect

from tests.browser.conftest import open_page, screenshot

QUERY = "?run=sidewalk_000&frame=120&models=multinet_s0"


def rect(page, sel: str) -> dict:  # noqa: ANN001
    return page.eval_on_selector(sel, "el => el.getBoundingClientRect().toJSON()")


def drag(page, sel: str, dx: float, dy: float) -> None:  # noqa: ANN001
    box = page.locator(sel).bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + dx / 2, y + dy / 2, steps=3)
    page.mouse.move(x + dx, y + dy, steps=3)
    page.mouse.up()


def test_resize_place_the_views_beside_and_keep_it(page, server) -> None:  # noqa: ANN001
    open_page(page, server, QUERY)
    runs, plot = rect(page, "#runs")["width"], rect(page, "canvas[data-plot='steer']")["height"]
    drag(page, "[data-pane-handle='runs']", 120, 0)
    assert abs(rect(page, "#runs")["width"] - (runs + 120)) <= 4
    drag(page, "[data-pane-handle='plot']", 0, -40)
    assert rect(page, "canvas[data-plot='steer']")["height"] >= plot + 30
    page.select_option("select[data-views-place]", "beside")
    moment, views = rect(page, "#moment"), rect(page, ".views-box")
    assert views["left"] >= moment["right"] - 1 and views["top"] < moment["bottom"]
    assert views["right"] <= rect(page, "#panels")["left"] + 1  # between the images and tools
    assert views["bottom"] <= page.viewport_size["height"]
    screenshot(page, "52-panes-resized-views-beside")

    page.set_default_timeout(180_000)  # beside, the views open at once: Rerun's 43 MB viewer
    open_page(page, server, QUERY)  # the same browser: the same layout
    assert abs(rect(page, "#runs")["width"] - (runs + 120)) <= 4
    expect(page.locator("select[data-views-place]")).to_have_value("beside")
    assert rect(page, ".views-box")["left"] >= rect(page, "#moment")["right"] - 1
    saved = json.loads(page.evaluate("localStorage.getItem('multinet-view:panes')"))
    assert saved["beside"] is True and saved["runs"] == round(runs + 120)

    page.dblclick("[data-pane-handle='runs']")
    assert abs(rect(page, "#runs")["width"] - runs) <= 2
    page.select_option("select[data-views-place]", "below")
    assert rect(page, ".views-box")["top"] >= rect(page, "#timeline")["bottom"] - 1
