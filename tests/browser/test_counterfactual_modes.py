"""Counterfactual modes in the page: in real Chromium against a real server, the "every mode"
toggle draws the shipped MultiNet's path under each of the three modes on the camera image, in
each mode's colour, the recorded mode's marked, and the mode-sensitivity lane under the
timeline; the mode-blind MultiNet's lane says "this model ignores the mode".
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.browser.conftest import Server, empty_workspace, screenshot, serving, watched_page
from tests.browser.ui_workspace import copy_sample_frames
from tests.mode_blind import write_mode_blind

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"
SOURCE = "sim-02-follow-day-wet-expert"
RUN = "follow-start"
N = 60


@pytest.fixture(scope="module")
def cf_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = empty_workspace(tmp_path_factory, "counterfactual")
    copy_sample_frames(SAMPLE / "runs" / f"{SOURCE}.h5", root / "runs" / f"{RUN}.h5", N,
                       modes_in_thirds=True)
    shutil.copy(SAMPLE / "models" / "multinet-sample.safetensors", root / "models")
    write_mode_blind(root / "models", "blind")
    with serving(root, "--no-rerun", "--no-viser") as server:
        yield server


@pytest.fixture
def cf_page(browser, cf_server: Server) -> Iterator[object]:  # noqa: ANN001
    yield from watched_page(browser, cf_server)


COUNT_COLOUR = """([hex, tol]) => {
  const c = document.querySelector("canvas[data-view='left-now']");
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  const want = [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16));
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (Math.abs(d[i] - want[0]) <= tol && Math.abs(d[i + 1] - want[1]) <= tol
        && Math.abs(d[i + 2] - want[2]) <= tol) n += 1;
  }
  return n;
}"""


def _open(page, server: Server, model: str, frame: int) -> None:  # noqa: ANN001
    page.goto(f"{server.url}/?run={RUN}&frame={frame}&models={model}")
    page.wait_for_selector("body[data-ready='true']")
    page.wait_for_selector("#moment[data-exact='true']")


def test_every_mode_of_the_shipped_multinet_on_the_image_and_the_lane(
        cf_page, cf_server: Server) -> None:
    page = cf_page
    _open(page, cf_server, "multinet-sample", 30)  # frame 30 is labelled follow
    with cf_server.api() as api:
        palette = api.get("/palette").json()["behavioral"]
    expect(page.locator("[data-sensitivity-lane]")).to_be_hidden()
    before = {m: page.evaluate(COUNT_COLOUR, [c, 8]) for m, c in palette.items()}
    page.check("[data-counterfactual-toggle]")
    page.wait_for_selector("[data-counterfactual][data-state='drawn'][data-frame='30']")
    cf = page.locator("[data-counterfactual]")
    expect(cf).to_have_attribute("data-modes", "direct,follow,furtive")
    expect(cf).to_have_attribute("data-recorded", "follow")
    assert float(cf.get_attribute("data-sensitivity")) > 0
    expect(page.locator("[data-counterfactual-text]")).to_contain_text("follow (recorded, solid)")
    after = {m: page.evaluate(COUNT_COLOUR, [c, 8]) for m, c in palette.items()}
    for mode in palette:  # each mode's path is drawn in its own colour
        assert after[mode] > before[mode] + 10, (mode, before, after)

    lane = page.locator("canvas[data-sensitivity-lane]")
    page.wait_for_selector("canvas[data-sensitivity-lane][data-lane-state='ready']",
                           timeout=240_000)
    expect(lane).to_be_visible()
    expect(lane).to_have_attribute("data-frames", str(N))
    expect(lane).to_have_attribute("data-ignores-mode", "false")
    expect(page.locator("[data-sensitivity-label]")).to_contain_text("whole run: median")
    expect(page.locator("[data-counterfactual-text]")).to_contain_text("m apart at step 10 here")
    screenshot(page, "40-counterfactual-modes")

    box = lane.bounding_box()  # a click on the lane moves the playhead there
    page.mouse.click(box["x"] + box["width"] * 50.5 / N, box["y"] + box["height"] / 2)
    page.wait_for_selector("[data-counterfactual][data-state='drawn'][data-frame='50']")
    expect(cf).to_have_attribute("data-recorded", "furtive")

    page.uncheck("[data-counterfactual-toggle]")
    expect(lane).to_be_hidden()


def test_the_mode_blind_model_is_said_to_ignore_the_mode(cf_page, cf_server: Server) -> None:
    page = cf_page
    _open(page, cf_server, "blind", 10)
    page.check("[data-counterfactual-toggle]")
    page.wait_for_selector("canvas[data-sensitivity-lane][data-lane-state='ready']",
                           timeout=240_000)
    expect(page.locator("canvas[data-sensitivity-lane]")).to_have_attribute(
        "data-ignores-mode", "true")
    expect(page.locator("[data-sensitivity-label]")).to_contain_text(
        "this model ignores the mode")
    page.wait_for_selector("[data-counterfactual][data-state='drawn']")
    assert float(page.get_attribute("[data-counterfactual]", "data-sensitivity")) == 0.0
    expect(page.locator("[data-counterfactual-text]")).to_contain_text("changes nothing")
