"""The plot panel (issue 27): in real Chromium against a real server, y fits the values shown
(a 0.01 difference no longer looks flat) and zooms with Shift+wheel, each model's other
predicted steps and an error plot (the server's per-moment error) can be added, every series
toggles, the crosshair is shared by the plots and the timeline, and the layout lives in the
address: a reload shows the same panel."""

from __future__ import annotations

import re

from playwright.sync_api import expect

from tests.browser.conftest import open_page, screenshot

QUERY = "?run=sidewalk_000&frame=180&models=multinet_s0,mtl_s0"


def y_range(page, plot: str) -> tuple[float, float]:  # noqa: ANN001
    lo, hi = page.get_attribute(f"canvas[data-plot='{plot}']", "data-y").split(",")
    return float(lo), float(hi)


def series(page, plot: str) -> int:  # noqa: ANN001
    return int(page.get_attribute(f"canvas[data-plot='{plot}']", "data-series"))


def test_fit_steps_error_plot_toggles_crosshair_and_the_address(page, server) -> None:  # noqa: ANN001
    open_page(page, server, QUERY)
    page.wait_for_function("Number(document.querySelector(\"canvas[data-plot='steer']\")"
                           ".dataset.drawn) > 0", timeout=120_000)
    assert y_range(page, "motor") == (0.0, 1.0) and series(page, "steer") == 3
    page.check("[data-plot-fit]")
    lo, hi = y_range(page, "motor")
    assert hi - lo < 0.5 and lo > 0, (lo, hi)  # motor stays within 0.54-0.66 here
    page.select_option("select[data-plot-steps]", "10")
    expect(page.locator("canvas[data-plot='steer']")).to_have_attribute("data-series", "5")
    page.check("[data-plot-panel='error']")
    error = page.locator("canvas[data-plot='error']")
    expect(error).to_be_visible()
    page.wait_for_function("Number(document.querySelector(\"canvas[data-plot='error']\")"
                           ".dataset.drawn) > 0")
    page.click("[data-plot-series] [data-series='truth']")
    expect(page.locator("canvas[data-plot='steer']")).to_have_attribute("data-series", "4")

    box = page.locator("canvas[data-plot='motor']").bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.7, box["y"] + box["height"] / 2)
    readout = page.locator("[data-plot-readout]")
    expect(readout).to_contain_text("error: multinet_s0")
    hover = readout.get_attribute("data-frame")
    expect(page.locator("#timeline .timeline-canvas")).to_have_attribute("data-hover", hover)
    shown = page.get_attribute("canvas[data-plot='motor']", "data-y")
    before = y_range(page, "motor")
    page.keyboard.down("Shift")
    page.mouse.wheel(0, -200)
    page.keyboard.up("Shift")
    page.wait_for_function("(y) => document.querySelector(\"canvas[data-plot='motor']\")"
                           ".dataset.y !== y", arg=shown)
    zoomed = y_range(page, "motor")
    assert zoomed[1] - zoomed[0] < before[1] - before[0], (before, zoomed)
    screenshot(page, "51-plot-panel")

    # the address is written on a 250 ms timer, which a loaded renderer runs after the input
    # events that followed the click: wait for the last change (the hidden truth), not the first
    expect(page).to_have_url(re.compile(r"hide=truth"), timeout=30_000)
    url = page.url
    assert "steps=1%2C10" in url and "plots=steer%2Cmotor%2Cerror" in url and "hide=truth" in url
    page.goto(url)  # the same address shows the same panel
    page.wait_for_selector("body[data-ready='true']")
    expect(page.locator("[data-plot-fit]")).to_be_checked()
    expect(page.locator("canvas[data-plot='error']")).to_be_visible()
    expect(page.locator("[data-plot-series] [data-series='truth']")).to_have_attribute(
        "data-hidden", "true")
    expect(page.locator("[data-plot-series] [data-series='mtl_s0@10']")).to_be_visible()
