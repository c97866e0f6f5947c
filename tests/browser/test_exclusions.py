"""Excluding frames in real Chromium against a real server: select a range, give a reason
(Enter), see the hatched band on the timeline and the range in the Labels tab and the API; take a
part back in with Shift+X; undo brings every frame back. The health panel counts the excluded
moments out of the usable ones.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from playwright.sync_api import expect

from tests.browser.conftest import Server, fresh_copy, open_page, screenshot, serving

RUN = "sidewalk_001"  # 240 frames


@pytest.fixture(scope="module")
def server(workspace_template, tmp_path_factory) -> Iterator[Server]:  # noqa: ANN001
    """A server of our own: these edits must not move the versions other browser tests expect."""
    with serving(fresh_copy(workspace_template, tmp_path_factory, "exclusions")) as s:
        yield s


def select_range(page, start_frac: float, stop_frac: float) -> tuple[int, int]:  # noqa: ANN001
    """Drag on the timeline's range strip; the selected frames [start, stop)."""
    box = page.locator("#timeline canvas.timeline-canvas").bounding_box()
    y = box["y"] + 60
    page.mouse.move(box["x"] + box["width"] * start_frac, y)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * (start_frac + stop_frac) / 2, y, steps=4)
    page.mouse.move(box["x"] + box["width"] * stop_frac, y, steps=4)
    page.mouse.up()
    selection = page.locator("[data-selection]")
    expect(selection).to_contain_text("frames ")
    start, last = (int(v) for v in re.findall(r"\d+", selection.inner_text())[:2])
    return start, last + 1


PATCH_SPREAD = """([x, y, w, h]) => {
  const c = document.querySelector('#timeline canvas.timeline-canvas');
  const d = window.devicePixelRatio || 1;
  const px = c.getContext('2d').getImageData(x * d, y * d, w * d, h * d).data;
  const values = [];
  for (let i = 0; i < px.length; i += 4) values.push(px[i] + px[i + 1] + px[i + 2]);
  const mean = values.reduce((a, b) => a + b, 0) / values.length;
  return Math.sqrt(values.reduce((a, v) => a + (v - mean) ** 2, 0) / values.length);
}"""


def band_spread(page, frac: float) -> float:  # noqa: ANN001
    """How striped the behavioral band is (std of brightness) in a 12 x 20 px patch at `frac`
    of the run: a flat mode colour is about 0, the hatch's lines make it large."""
    width = page.locator("#timeline canvas.timeline-canvas").bounding_box()["width"]
    return page.evaluate(PATCH_SPREAD, [width * frac - 6, 24, 12, 20])


USABLE = """() => [...document.querySelectorAll('#tab-health [data-health-modes] tr')].slice(1)
  .reduce((n, tr) => n + Number(tr.children[2].textContent), 0)"""


def usable_in_health_panel(page) -> int:  # noqa: ANN001
    """The Health tab's usable moments over every mode, as the page shows them."""
    page.click("[role=tab][data-tab='health']")
    expect(page.locator("#tab-health")).to_have_attribute("data-loaded", "true", timeout=60_000)
    usable = page.evaluate(USABLE)
    page.click("[role=tab][data-tab='labels']")
    return usable


def test_exclude_a_range_see_it_hatched_take_part_back_and_undo(page, server: Server) -> None:
    open_page(page, server, f"?run={RUN}&frame=5")
    before = usable_in_health_panel(page)
    assert band_spread(page, 0.45) < 5 and band_spread(page, 0.9) < 5  # flat mode colours
    start, stop = select_range(page, 0.35, 0.55)
    page.fill("[data-exclusion-reason]", "camera covered")
    page.press("[data-exclusion-reason]", "Enter")  # saves, and gives the keys back
    expect(page.locator("[data-labels-status]")).to_have_attribute("data-status", "saved")
    expect(page.locator("[data-labels-status]")).to_contain_text("excluded")
    canvas = page.locator("#timeline canvas.timeline-canvas")
    expect(canvas).to_have_attribute("data-exclusions", f"{start}-{stop}")
    assert band_spread(page, 0.45) > 30  # hatched inside the range
    assert band_spread(page, 0.9) < 5  # and flat outside it
    item = page.locator(f"[data-exclusions] li[data-exclusion='{start}-{stop}']")
    expect(item).to_contain_text("camera covered")
    expect(page.locator("[data-edits] li[data-kind='exclude']")).to_have_count(1)
    screenshot(page, "exclusions-01-excluded")
    with server.api() as api:
        labels = api.get(f"/runs/{RUN}/labels").json()
    assert labels["exclusions"] == [{"start": start, "stop": stop, "reason": "camera covered"}]
    with server.api() as api:
        report = api.get("/health-report").json()
    after = usable_in_health_panel(page)
    assert after == sum(m["usable_moments"] for m in report["modes"])
    # every moment that touches the range is out: at least the range's own frames, and fewer
    # than the range plus a moment's 11 other frames on each side
    assert stop - start <= before - after < stop - start + 2 * 11

    # Shift+X over a middle part takes it back in: two ranges are left
    mid_start, mid_stop = select_range(page, 0.43, 0.47)
    page.keyboard.press("Shift+X")
    expect(page.locator("[data-labels-status]")).to_contain_text("back in the data")
    expect(canvas).to_have_attribute(
        "data-exclusions", f"{start}-{mid_start} {mid_stop}-{stop}")
    expect(page.locator("[data-exclusions] li")).to_have_count(2)

    # a reload keeps them; undo twice brings every frame back
    page.reload()
    page.wait_for_selector("body[data-ready='true']")
    expect(canvas).to_have_attribute("data-exclusions", f"{start}-{mid_start} {mid_stop}-{stop}")
    page.click("button[data-undo]")
    expect(canvas).to_have_attribute("data-exclusions", f"{start}-{stop}")
    page.click("button[data-undo]")
    expect(canvas).to_have_attribute("data-exclusions", "")
    expect(page.locator("[data-exclusions] li")).to_have_count(0)
    expect(page.locator("[data-exclusions-empty]")).to_be_visible()
    assert band_spread(page, 0.45) < 5
    with server.api() as api:
        assert api.get(f"/runs/{RUN}/labels").json()["exclusions"] == []


def test_excluding_without_a_selection_says_how(page, server: Server) -> None:
    open_page(page, server, f"?run={RUN}&frame=5")
    page.keyboard.press("x")
    expect(page.locator("[data-toast='error']")).to_contain_text("select frames")
