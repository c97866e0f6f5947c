"""Marker lanes under the timeline (issue 27): in real Chromium against a real server, the
compared models' worst moments, their largest disagreements and the run's takeovers are drawn
one lane each from the server's numbers; a click on a marker jumps to its frame; a lane turned
off stays off in this browser."""

from __future__ import annotations

from playwright.sync_api import expect

from tests.browser.conftest import open_page, screenshot

RUN = "sidewalk_000"  # 360 frames; corrections start at frames 72 and 240


def lanes(page) -> dict[str, int]:  # noqa: ANN001
    text = page.get_attribute("[data-marker-lanes]", "data-lanes") or ""
    out: dict[str, int] = {}
    for part in filter(None, text.split(",")):
        lane, n = part.split(":")
        out[lane] = out.get(lane, 0) + int(n)
    return out


def test_lanes_draw_the_servers_markers_and_a_click_jumps(page, server) -> None:  # noqa: ANN001
    open_page(page, server, f"?run={RUN}&frame=10&models=multinet_s0,mtl_s0&split=all")
    page.wait_for_selector("#tab-compare[data-scores='ready']", state="attached", timeout=180_000)
    page.wait_for_function("(document.querySelector('[data-marker-lanes]').dataset.lanes || '')"
                           ".includes('disagree:') && !/worst:0/.test(document.querySelector("
                           "'[data-marker-lanes]').dataset.lanes)", timeout=60_000)
    seen = lanes(page)
    with server.api() as api:
        scores = api.get(f"/runs/{RUN}/scores",
                         params={"models": "multinet_s0,mtl_s0", "split": "all"}).json()
    worst = sum(len(m["worst"]) for m in scores["models"].values())
    assert seen["worst"] == worst > 0
    assert seen["disagree"] == len(scores["disagreement"]["top"]) > 0
    assert seen["takeover"] == 2  # where the two corrections start
    screenshot(page, "50-marker-lanes")

    canvas = page.locator("[data-marker-lanes]")
    box = canvas.bounding_box()
    drawn = [r for r in page.get_attribute("[data-marker-lanes]", "data-lanes").split(",")
             if not r.endswith(":0")]  # a lane without markers takes no row
    row = next(i for i, r in enumerate(drawn) if r.startswith("takeover"))
    y = box["y"] + row * 8 + 3
    page.mouse.click(box["x"] + box["width"] * 241 / 360, y)  # beside the second takeover
    expect(canvas).to_have_attribute("data-jumped", "takeover:240")
    page.wait_for_selector("#timeline .timeline-canvas[data-frame='240']")

    page.click("[data-lanes-menu] summary")  # the lanes' boxes, in a menu beside the speed
    page.uncheck("[data-lane-toggles] input[data-lane='review']")
    assert "review" not in lanes(page)
    open_page(page, server, f"?run={RUN}&frame=10&models=multinet_s0")  # the same browser
    expect(page.locator("[data-lane-toggles] input[data-lane='review']")).not_to_be_checked()
    assert "review" not in lanes(page)
