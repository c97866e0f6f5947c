"""The bugs a new user hit (issue 27), each in real Chromium against a real server over a real
workspace: the template's runs and models, the first 60 frames of a shipped sample run (the car
pulls away: slow moments), the shipped sample models, and a MultiNet whose name sorts first.
Each test failed before its fix.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.browser.conftest import Server, _start, _stop, open_page
from tests.browser.test_exclusions import select_range
from tests.browser.ui_workspace import copy_sample_frames
from tests.mode_blind import write_mode_blind

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"
SLOW_RUN = "creep"  # frames 300-359 of the furtive sample run: ~0.8 m/s, 10 steps ~27 cm
SHIPPED = ["multinet-sample", "mtl-sample"]


@pytest.fixture(scope="module")
def server(workspace_template, tmp_path_factory) -> Iterator[Server]:  # noqa: ANN001
    """A server of our own: label edits and model choices here must not reach other tests."""
    folder = tmp_path_factory.mktemp("round3") / "workspace"
    shutil.copytree(workspace_template, folder)
    copy_sample_frames(SAMPLE / "runs" / "sim-03-furtive-evening-expert.h5",
                       folder / "runs" / f"{SLOW_RUN}.h5", 60, start=300, modes_in_thirds=True)
    for f in (SAMPLE / "models").glob("*.safetensors"):
        shutil.copy(f, folder / "models")
    write_mode_blind(folder / "models", "a-quick")  # a MultiNet that sorts before the others
    s = _start(folder, 90, "--no-rerun", "--no-viser")
    yield s
    _stop(s.proc)


def ticked(page) -> list[str]:  # noqa: ANN001
    return page.eval_on_selector_all(
        "#tab-compare [data-models] input[type=checkbox]:checked", "els => els.map(e => e.value)")


def test_the_exclusion_reason_box_empties_once_the_exclusion_is_saved(page, server) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_001&frame=5&models=multinet_s0")
    select_range(page, 0.30, 0.40)
    box = page.locator("[data-exclusion-reason]")
    box.fill("blurred lens")
    box.press("Enter")
    expect(page.locator("[data-labels-status]")).to_contain_text("(blurred lens)")
    expect(box).to_have_value("")  # the next exclusion does not inherit the reason
    select_range(page, 0.60, 0.65)
    page.keyboard.press("x")
    expect(page.locator("[data-labels-status]")).to_contain_text("excluded from training")
    reasons = page.eval_on_selector_all("[data-exclusions] li",
                                        "els => els.map(e => e.textContent)")
    assert len(reasons) == 2 and sum("blurred lens" in r for r in reasons) == 1, reasons


def test_moments_per_epoch_below_the_batch_size_is_refused_by_the_form_and_the_server(
        page, server) -> None:  # noqa: ANN001
    with server.api() as api:
        rules = api.get("/jobs/rules").json()
        assert rules["batch_size_default"]["experiment"] == 64
        r = api.post("/jobs", json={"kind": "experiment",
                                    "params": {"moments_per_epoch": 32, "epochs": 1}})
        assert r.status_code == 422 and "below batch_size 64" in r.json()["detail"], r.text
        jobs_before = len(api.get("/jobs").json())
    open_page(page, server, "?run=sidewalk_001&models=multinet_s0")
    page.click("[role=tab][data-tab='evaluate']")
    form = page.locator("form[data-experiment]")
    form.locator("input[name=moments_per_epoch]").fill("32")
    form.locator("button[type=submit]").click()
    expect(form.locator("[data-field-error='moments_per_epoch']")).to_contain_text(
        "at least the batch size (64)")
    page.click("[role=tab][data-tab='train']")  # the train form checks against its own batch
    train = page.locator("form[data-train-form]")
    page.click("form[data-train-form] summary")
    train.locator("input[name=batch_size]").fill("128")
    train.locator("input[name=moments_per_epoch]").fill("100")
    train.locator("button[type=submit]").click()
    expect(train.locator("[data-field-error='moments_per_epoch']")).to_contain_text(
        "at least the batch size (128)")
    with server.api() as api:
        assert len(api.get("/jobs").json()) == jobs_before  # nothing was queued


OVERLAPS = """([toast, others]) => {
  const a = document.querySelector(toast).getBoundingClientRect();
  return others.flatMap((sel) => [...document.querySelectorAll(sel)].filter((el) => {
    const b = el.getBoundingClientRect();
    return b.width && a.left < b.right && b.left < a.right && a.top < b.bottom && b.top < a.bottom;
  }).map(() => sel));
}"""


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)], ids=["1280x800", "1920x1080"])
def test_an_error_toast_leaves_the_tab_bar_header_timeline_and_drive_clear(
        page, server, size) -> None:  # noqa: ANN001
    page.set_viewport_size({"width": size[0], "height": size[1]})
    page.console.allow("404")
    open_page(page, server, "?run=no-such-run")
    expect(page.locator("[data-toast='error']")).to_contain_text("no-such-run")
    keep_clear = ["header.top", "#panels nav.tabs [role=tab]", "#timeline", "#moment .moment-head"]
    assert page.evaluate(OVERLAPS, ["#toasts", keep_clear]) == []
    page.click("[role=tab][data-tab='drive']")
    heading = "#tab-drive > *:first-child"
    page.wait_for_selector(heading)
    assert page.evaluate(OVERLAPS, ["#toasts", [heading, "#panels nav.tabs [role=tab]"]]) == []


def test_lowest_autonomy_first_lists_the_runs_a_network_drove_first(page, server) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_001&models=multinet_s0")
    page.select_option("select[name=sort]", "autonomy")
    expect(page.locator("[data-runs] li[data-run]").first).to_have_attribute(
        "data-run", "sidewalk_000")  # the only run with autonomy; the expert-only ones after it
    rows = page.eval_on_selector_all("[data-runs] li[data-run]",
                                     "els => els.map(e => e.dataset.run)")
    assert rows[0] == "sidewalk_000" and sorted(rows[1:]) == rows[1:], rows


def test_a_fresh_page_compares_the_shipped_models_then_the_last_chosen(page, server) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_001")
    expect(page.locator("#tab-compare [data-model='multinet-sample'] input")).to_be_checked()
    assert sorted(ticked(page)) == sorted(SHIPPED)  # not a-quick, the MultiNet sorting first
    page.click("[role=tab][data-tab='compare']")
    page.uncheck("#tab-compare [data-model='mtl-sample'] input")
    page.check("#tab-compare [data-model='multinet_s0'] input")
    expect(page).to_have_url(re.compile("models=multinet-sample%2Cmultinet_s0|"
                                        "models=multinet-sample,multinet_s0"))
    open_page(page, server, "?run=sidewalk_001")  # the same browser, no models in the address
    expect(page.locator("#tab-compare [data-model='multinet_s0'] input")).to_be_checked()
    assert ticked(page) == ["multinet-sample", "multinet_s0"]


def in_image_px(pixels: list) -> float:
    """A strip's length inside the 168x94 image, as the page measures it (data-path-px)."""
    inside = [p if p and 0 <= p[0] <= 168 and 0 <= p[1] <= 94 else None for p in pixels]
    return sum(((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5
               for a, b in zip(inside, inside[1:], strict=False) if a and b)


def test_a_slow_moment_s_paths_are_stretched_to_read_and_said(page, server) -> None:  # noqa: ANN001
    frame = 50  # labelled furtive: the car creeps, its 10 steps a stub on the image
    with server.api() as api:
        plain = api.get(f"/runs/{SLOW_RUN}/trajectories/{frame}",
                        params={"models": "multinet-sample"}).json()
    assert plain["scale"] == 1.0  # asked without min_px: drawn as they are
    stub = max(in_image_px(p["pixels"]) for p in [plain["ground_truth"], *plain["models"].values()])
    assert stub < 20, stub
    open_page(page, server, f"?run={SLOW_RUN}&frame={frame}&models=multinet-sample")
    moment = page.locator("#moment")
    page.wait_for_selector("#moment[data-paths='drawn'][data-paths-scale]")
    scale = float(moment.get_attribute("data-paths-scale"))
    assert scale > 1, "the stub was drawn as it is"
    assert float(moment.get_attribute("data-path-px")) >= 20
    expect(page.locator("[data-paths-scale-note]")).to_be_visible()
    expect(page.locator("[data-paths-scale-note]")).to_contain_text(f"×{scale:g}")

    page.check("[data-counterfactual-toggle]")  # every mode: three paths, three labels apart
    cf = page.locator("[data-counterfactual]")
    page.wait_for_selector(f"[data-counterfactual][data-state='drawn'][data-frame='{frame}']",
                           timeout=120_000)
    boxes = [b[1:] for b in json.loads(cf.get_attribute("data-labels"))]
    assert len(boxes) == 3, boxes
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            apart = a[0] + a[2] <= b[0] or b[0] + b[2] <= a[0] or a[1] + a[3] <= b[1] \
                or b[1] + b[3] <= a[1]
            assert apart, (a, b)


PLAY_AND_WATCH = """() => new Promise((done) => {
  const moment = document.querySelector('#moment');
  const c = document.querySelector("canvas[data-view='left-now']");
  const g = c.getContext('2d');
  const seen = { ticks: 0, exact: 0, blank: 0 };
  const button = document.querySelector('button[data-play]');
  button.click();
  const watch = () => {
    seen.ticks += 1;
    if (moment.dataset.exact === 'true') seen.exact += 1;
    const px = g.getImageData(c.width / 2, c.height / 4, 1, 1).data;  // the sky, never #2a2f36
    if (px[0] === 0x2a && px[1] === 0x2f && px[2] === 0x36) seen.blank += 1;
    if (button.dataset.playing === 'true') requestAnimationFrame(watch);
    else done(seen);
  };
  requestAnimationFrame(watch);
})"""


def test_4x_playback_shows_the_playhead_s_own_frames_and_never_a_blank_one(page, server) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_000&frame=0&models=multinet_s0")
    # the server's own work (the model's predictions of the run) done first: frames then come
    # as fast as this machine serves them, and playback asks only for what it can show
    page.wait_for_selector("#tab-compare[data-scores='ready']", state="attached", timeout=180_000)
    page.select_option("select[data-speed]", "4")
    seen = page.evaluate(PLAY_AND_WATCH)
    assert seen["ticks"] > 10, seen
    assert seen["blank"] == 0, seen  # before: 13 of 15 ticks showed the empty canvas
    # how many ticks are exact depends on how fast this machine serves frames (a third under a
    # load average of 14 on 2 cores, over half when quieter): a figure for benchmarks, not an
    # assert here; what must hold on any machine: some ticks exact, and the paused playhead
    # shows its own frame's images
    assert seen["exact"] >= 1, seen
    page.wait_for_selector("#moment[data-exact='true']", state="attached", timeout=120_000)


def test_the_jump_box_empties_once_its_jump_is_taken_or_left_behind(page, server) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_000&frame=10&models=multinet_s0")
    box = page.locator("form[data-jump] input")
    box.fill("120")
    box.press("Enter")
    page.wait_for_selector("#timeline .timeline-canvas[data-frame='120']")
    expect(box).to_have_value("")
    box.fill("999")
    box.press("Enter")
    expect(page.locator("[data-jump-error]")).to_contain_text("outside this run")
    tl = page.locator("#timeline canvas.timeline-canvas").bounding_box()
    page.mouse.click(tl["x"] + tl["width"] * 0.25, tl["y"] + 30)  # the playhead moves elsewhere
    page.wait_for_function(
        "document.querySelector('#timeline .timeline-canvas').dataset.frame !== '120'")
    expect(box).to_have_value("")
    expect(page.locator("[data-jump-error]")).to_have_text("")


WHOLE = """(sel) => {
  const el = document.querySelector(sel);
  const r = el.getBoundingClientRect();
  return { cut: el.scrollWidth > el.clientWidth + 1, right: r.right, bottom: r.bottom,
           card: el.closest('.card').getBoundingClientRect().right, text: el.textContent };
}"""


def test_the_hover_readout_and_the_saliency_line_are_whole_at_1280(page, server) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_000&frame=180&models=multinet_s0,mtl_s0")
    page.wait_for_function("Number(document.querySelector(\"canvas[data-plot='steer']\")"
                           ".dataset.drawn) > 0", timeout=120_000)
    c = page.locator("canvas[data-plot='steer']").bounding_box()
    page.mouse.move(c["x"] + c["width"] * 0.6, c["y"] + c["height"] / 2)
    expect(page.locator("[data-plot-readout]")).to_contain_text("mtl_s0")
    readout = page.evaluate(WHOLE, "[data-plot-readout]")
    assert not readout["cut"] and readout["right"] <= readout["card"], readout
    page.check("[data-saliency-on]")
    status = page.locator("[data-saliency-status]")
    expect(status).to_contain_text("share: left t−1", timeout=120_000)
    line = page.evaluate(WHOLE, "[data-saliency-status]")
    assert not line["cut"] and line["right"] <= line["card"], line
    moment = page.evaluate("document.querySelector('#moment').getBoundingClientRect().bottom")
    assert line["bottom"] <= moment, (line, moment)  # inside the card, not under its edge
