"""A new user's journey through the page, in real Chromium against a real server: open, pick a
run, scrub, step with keys, label a range and find it kept after a reload, compare models,
train a little and watch it progress, export the run and get a valid .rrd, see Rerun and viser.

Every wait is on DOM state (data- attributes the page sets), never on sleeps.
"""

from __future__ import annotations

import importlib.util
import re
import time

import pytest
from playwright.sync_api import expect

from tests.browser.conftest import Server, open_page, screenshot


def frame_of(page) -> int:  # noqa: ANN001
    return int(page.get_attribute("#timeline .timeline-canvas", "data-frame"))


def wait_frame(page, frame: int) -> None:  # noqa: ANN001
    page.wait_for_selector(f"#moment[data-shown-frame='{frame}'][data-exact='true']")


def test_open_shows_runs_and_the_first_moment(page, server: Server) -> None:
    open_page(page, server)
    rows = page.locator("[data-runs] li[data-run]")
    expect(rows).to_have_count(2)
    first = page.locator("li[data-run='sidewalk_000']")
    expect(first).to_contain_text("12.0 s")
    expect(first).to_contain_text("2 corrections")
    expect(first).to_contain_text("autonomy 91.")
    expect(page.locator("li[data-run='sidewalk_001']")).to_contain_text("expert only")
    expect(page.locator("[data-run-title]")).to_have_text("sidewalk_000")
    # the ground-truth path is drawn on the camera image
    page.wait_for_selector("#moment[data-paths='drawn']")
    screenshot(page, "01-open")


# A drag driven from inside the page, one pointer move per display frame for 1.5 s, through the
# same pointer listeners a mouse reaches: it measures the page, not the test driver's latency.
DRAG_IN_PAGE = """async () => {
  const c = document.querySelector('#timeline .timeline-canvas');
  const r = c.getBoundingClientRect();
  const y = r.top + 30;
  const at = (x) => ({ clientX: r.left + x, clientY: y, pointerId: 1, button: 0, buttons: 1,
                       bubbles: true, pointerType: 'mouse', isPrimary: true });
  c.dispatchEvent(new PointerEvent('pointerdown', at(5)));
  const t0 = performance.now();
  let ticks = 0;
  await new Promise((done) => {
    const step = (now) => {
      ticks += 1;
      const phase = ((now - t0) / 750) % 2;  // across in 0.75 s, back in 0.75 s
      const x = 5 + (r.width - 10) * (phase < 1 ? phase : 2 - phase);
      c.dispatchEvent(new PointerEvent('pointermove', at(x)));
      if (now - t0 < 1500) requestAnimationFrame(step); else done();
    };
    requestAnimationFrame(step);
  });
  c.dispatchEvent(new PointerEvent('pointerup', at(5)));
  return ticks / ((performance.now() - t0) / 1000);  // the browser's own animation frame rate
}"""


def test_pick_a_run_and_scrub_smoothly(page, server: Server) -> None:
    open_page(page, server)
    page.click("li[data-run='sidewalk_001'] button")
    expect(page.locator("[data-run-title]")).to_have_text("sidewalk_001")
    page.wait_for_url(re.compile(r"run=sidewalk_001"))
    # a real mouse drag on the bands scrubs
    box = page.locator("#timeline .timeline-canvas").bounding_box()
    y = box["y"] + 30
    page.mouse.move(box["x"] + 5, y)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * 0.4, y, steps=10)
    page.mouse.move(box["x"] + box["width"] * 0.7, y, steps=10)
    page.mouse.up()
    frame = frame_of(page)
    assert 0.6 * 240 <= frame <= 0.8 * 240, frame
    wait_frame(page, frame)
    # a drag driven by the browser's animation frames moves the playhead through the run; how
    # many frames it draws a second is a speed, measured against the browser's own frame rate
    # by benchmarks/scrub_fps.py (a clock assert here fails on a loaded machine, proving nothing)
    ticks = page.evaluate(DRAG_IN_PAGE)
    canvas = page.locator("#timeline .timeline-canvas")
    moments = int(canvas.get_attribute("data-drag-moments"))
    print(f"scrub: {moments} distinct moments shown, {ticks:.1f} animation frames/s offered")
    assert moments >= 2, f"the drag showed {moments} moment(s): the playhead did not follow it"
    wait_frame(page, frame_of(page))  # the images catch up with the playhead
    screenshot(page, "02-scrubbed")


def test_keys_step_play_and_the_url_holds_the_moment(page, server: Server) -> None:
    open_page(page, server, "?run=sidewalk_000&frame=100")
    wait_frame(page, 100)
    page.keyboard.press("ArrowRight")
    wait_frame(page, 101)
    page.keyboard.press("Shift+ArrowRight")
    wait_frame(page, 111)
    page.keyboard.press("ArrowLeft")
    wait_frame(page, 110)
    page.keyboard.press("Shift+ArrowLeft")
    wait_frame(page, 100)
    page.keyboard.press("End")
    wait_frame(page, 359)
    page.keyboard.press("Home")
    wait_frame(page, 0)
    page.keyboard.press("Space")
    page.wait_for_selector("button[data-play][data-playing='true']")
    page.wait_for_function(
        "Number(document.querySelector('#timeline .timeline-canvas').dataset.frame) > 15")
    page.keyboard.press("Space")
    page.wait_for_selector("button[data-play][data-playing='false']")
    stopped = frame_of(page)
    page.keyboard.press("Shift+ArrowRight")
    wait_frame(page, stopped + 10)
    page.wait_for_url(re.compile(rf"frame={stopped + 10}\b"))
    link = page.url
    page.goto("about:blank")
    page.goto(link)  # a link opens the same moment
    page.wait_for_selector("body[data-ready='true']")
    wait_frame(page, stopped + 10)
    expect(page.locator("[data-moment-label]")).to_contain_text(f"frame {stopped + 10} /")


def select_range(page, start_frac: float, stop_frac: float) -> None:  # noqa: ANN001
    box = page.locator("#timeline .timeline-canvas").bounding_box()
    y = box["y"] + 60  # the range strip under the bands
    page.mouse.move(box["x"] + box["width"] * start_frac, y)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] * (start_frac + stop_frac) / 2, y, steps=4)
    page.mouse.move(box["x"] + box["width"] * stop_frac, y, steps=4)
    page.mouse.up()


def test_label_a_range_keep_it_after_reload_undo_and_conflict(page, server: Server) -> None:
    open_page(page, server, "?run=sidewalk_001&frame=10")
    select_range(page, 0.05, 0.25)  # in the direct third
    selection = page.locator("[data-selection]")
    expect(selection).to_contain_text("frames ")
    start, stop = (int(v) for v in re.findall(r"\d+", selection.inner_text())[:2])
    page.click("button[data-mode='furtive']")
    expect(page.locator("[data-labels-status]")).to_have_attribute("data-status", "saved")
    expect(page.locator("[data-edits] li")).to_have_count(1)
    screenshot(page, "03-labelled")
    with server.api() as api:
        labels = api.get("/runs/sidewalk_001/labels").json()
    assert labels["version"] == 1
    assert labels["edits"][0] | {"at": None} == {
        "kind": "mode", "start": start, "stop": stop + 1, "mode": "furtive", "reason": None,
        "reviewed": None, "made_on": 0, "at": None}
    page.reload()
    page.wait_for_selector("body[data-ready='true']")
    expect(page.locator("[data-edits] li")).to_have_count(1)
    expect(page.locator("[data-edits] li")).to_contain_text("furtive")
    open_page(page, server, f"?run=sidewalk_001&frame={(start + stop) // 2}")
    expect(page.locator("[data-moment-label]")).to_contain_text("furtive")
    page.click("button[data-undo]")
    expect(page.locator("[data-labels-status]")).to_contain_text("undone")
    expect(page.locator("[data-edits] li")).to_have_count(0)
    expect(page.locator("[data-moment-label]")).to_contain_text("direct")
    # someone else edits the labels meanwhile: the page says so and shows theirs
    page.console.allow(r"status of 409")
    with server.api() as api:
        r = api.post("/runs/sidewalk_001/labels/edits",
                     json={"start": 200, "stop": 230, "mode": "follow", "version": 2})
        assert r.status_code == 200, r.text
    select_range(page, 0.05, 0.1)
    page.click("button[data-mode='follow']")
    toast = page.locator("[data-toast='error']", has_text="changed")
    expect(toast).to_be_visible()
    expect(toast).to_contain_text("Labels changed elsewhere")
    expect(page.locator("[data-edits] li")).to_have_count(1)
    expect(page.locator("[data-edits] li")).to_contain_text("200–229")
    screenshot(page, "04-label-conflict")


def test_compare_models_table_and_jumps(page, server: Server) -> None:
    # sidewalk_001: 240 expert frames, one split segment, so its validation split is empty and
    # Compare says why; its moments are all "train", and "all" scores every one of them
    open_page(page, server, "?run=sidewalk_001&frame=50")
    page.click("[role=tab][data-tab='compare']")
    expect(page.locator(".model-choice")).to_have_count(2)
    expect(page.locator(".model-choice input:checked")).to_have_count(2)
    expect(page.locator("select[data-split]")).to_have_value("val")
    expect(page.locator("[data-error-table][data-split='val'] thead th")).to_have_count(
        4, timeout=60_000)
    for mode in ("direct", "follow", "furtive", "all"):
        cells = page.locator(f"[data-error-table] tr[data-mode='{mode}'] td")
        expect(cells).to_have_count(3)  # two models and ΔLoss %
        expect(cells.first).to_have_text("–")
    expect(page.locator("[data-split-note]")).to_contain_text("no val moments")
    expect(page.locator("button[data-jump='worst']")).to_be_disabled()
    page.select_option("select[data-split]", "all")
    expect(page.locator("[data-error-table][data-split='all'] tbody tr")).to_have_count(
        4, timeout=60_000)
    for mode in ("direct", "follow", "furtive", "all"):
        cells = page.locator(f"[data-error-table] tr[data-mode='{mode}'] td")
        expect(cells).to_have_count(3)
        assert re.fullmatch(r"\d+\.\d{4}", cells.first.inner_text())
    expect(page.locator("[data-split-note]")).to_have_text("")
    page.click("button[data-jump='worst']")
    expect(page.locator("[data-jump-status]")).to_contain_text("worst moment 1 of")
    status = page.inner_text("[data-jump-status]")
    worst = int(re.search(r"frame (\d+), (multinet_s0|mtl_s0) ", status).group(1))
    wait_frame(page, worst)
    page.click("button[data-jump='disagree']")
    expect(page.locator("[data-jump-status]")).to_contain_text("largest disagreement 1 of")
    wait_frame(page, int(re.search(r"frame (\d+)", page.inner_text("[data-jump-status]")).group(1)))
    page.wait_for_selector("#moment[data-paths='drawn']")
    screenshot(page, "05-compare")


def test_train_shows_progress_and_the_model_appears(page, server: Server) -> None:
    open_page(page, server)
    page.click("[role=tab][data-tab='train']")
    page.select_option("select[name=kind]", "multinet")
    page.fill("input[name=epochs]", "2")
    page.fill("input[name=name]", "ui_trained")
    page.click("#tab-train summary")
    page.fill("input[name=moments_per_epoch]", "64")
    page.fill("input[name=batch_size]", "32")
    page.fill("input[name=segment_frames]", "60")
    page.uncheck("input[name=runs][value='sidewalk_000']")  # train on the expert run only
    page.click("button[data-start-train]")
    card = page.locator(".job-card").first
    expect(card).to_have_attribute("data-state", re.compile("queued|running"))
    page.wait_for_selector(".job-card[data-state='running']", timeout=60_000)
    page.wait_for_function(
        "[...document.querySelectorAll('.job-card')].some(c => Number(c.dataset.progress) > 0"
        " && Number(c.dataset.progress) < 1)", timeout=90_000)
    screenshot(page, "06-training")
    page.wait_for_selector(".job-card[data-state='succeeded']", timeout=150_000)
    page.wait_for_selector("[data-loss-curves][data-epochs='2']")
    screenshot(page, "07-trained")
    with server.api() as api:
        job = next(j for j in api.get("/jobs").json() if j["params"].get("name") == "ui_trained")
        model = next(m for m in api.get("/models").json() if m["name"] == "ui_trained")
    assert job["params"]["runs"] == ["sidewalk_001"]
    assert job["params"]["lr"] == 0.1 and job["params"]["output_init"] == "mean"
    assert model["meta"]["train_config"]["lr"] == 0.1
    page.click("[role=tab][data-tab='compare']")
    expect(page.locator(".model-choice[data-model='ui_trained']")).to_be_visible()
    expect(page.locator(".model-choice[data-model='ui_trained'] input")).to_be_checked()


@pytest.mark.skipif(importlib.util.find_spec("viewer.commands.export") is None,
                    reason="the export command (issue: Rerun export) is not in this checkout yet")
def test_export_downloads_a_valid_rrd(page, server: Server, tmp_path) -> None:  # noqa: ANN001
    open_page(page, server, "?run=sidewalk_001&frame=5")
    page.click("[role=tab][data-tab='export']")
    page.click("button[data-export]")
    page.wait_for_selector("[data-export-jobs] .job-card[data-state='succeeded']", timeout=120_000)
    link = page.locator(".export-ready a[data-recording='sidewalk_001.rrd']")
    with page.expect_download() as info:
        link.click()
    path = tmp_path / "sidewalk_001.rrd"
    info.value.save_as(path)
    data = path.read_bytes()
    assert data[:4] == b"RRF2", f"not a Rerun recording: starts with {data[:8]!r}"
    import rerun as rr

    entities = {chunk.entity_path for chunk in rr.chunk.RrdReader(path).stream()}
    print("exported entities:", sorted(entities))
    assert any("camera" in e for e in entities), entities
    assert any("multinet_s0" in e for e in entities), f"no predictions of multinet_s0: {entities}"
    screenshot(page, "08-exported")


def test_a_failing_request_is_a_readable_message(page, server: Server) -> None:
    open_page(page, server, "?run=no_such_run")
    toast = page.locator("[data-toast='error']").first
    expect(toast).to_contain_text("no_such_run")
    # the page still opens a run it has
    expect(page.locator("[data-run-title]")).to_have_text("sidewalk_000")
    page.click("[role=tab][data-tab='train']")
    page.fill("input[name=epochs]", "0")
    page.click("button[data-start-train]")
    expect(page.locator("[data-toast='error']", has_text="epochs")).to_be_visible()
    # the trainer's rule that an epoch holds a batch (the server's, GET /jobs/rules) is said
    # before a job queues (issue 27: the job used to start and fail; the server refuses it too,
    # tests/browser/test_page_round3.py)
    page.fill("input[name=epochs]", "1")
    page.click("#tab-train summary")
    page.fill("input[name=batch_size]", "64")
    page.fill("input[name=moments_per_epoch]", "8")
    cards = page.locator("[data-train-jobs] .job-card").count()
    page.click("button[data-start-train]")
    refusal = page.locator("[data-toast='error']", has_text="at least the batch size (64)")
    expect(refusal).to_be_visible(timeout=60_000)
    expect(page.locator("[data-field-error='moments_per_epoch']")).to_contain_text("not 8")
    assert page.locator("[data-train-jobs] .job-card").count() == cards  # nothing was queued


def _wait_for_predictions(server: Server, run: str, timeout_s: float = 120) -> None:
    """Poll the API until every model's predictions for the run are computed."""
    deadline = time.monotonic() + timeout_s
    with server.api() as api:
        for model in api.get("/models").json():
            url = f"/runs/{run}/predictions"
            while api.get(url, params={"model": model["name"]}).status_code != 200:
                assert time.monotonic() < deadline, f"predictions of {model['name']} never came"
                time.sleep(0.25)


def test_rerun_and_viser_views_follow_the_run(page, server: Server) -> None:
    # generous waits: SwiftShader paints Rerun on the page's main thread, and a loaded machine
    # slows every step of the page while it does
    page.set_default_timeout(120_000)
    _wait_for_predictions(server, "sidewalk_000")  # else Rerun is shown twice: without, then with
    open_page(page, server, "?run=sidewalk_000&frame=30")
    page.click("details.views-box summary")
    rerun = page.locator("[data-view='rerun']")
    expect(rerun).to_have_attribute("data-available", "true")
    src = page.get_attribute("[data-view='rerun'] iframe", "src")
    assert "renderer=webgl" in src
    # the 43 MB wasm takes ~25 s headless; the app sizes its canvas (300x150 before) once it runs
    canvas = page.frame_locator("[data-view='rerun'] iframe").locator("canvas").first
    canvas.wait_for(timeout=40_000)
    viewer = next(f for f in page.frames if "/rerun/" in f.url)  # on the page's own origin
    viewer.wait_for_function(
        "() => { const c = document.querySelector('canvas'); return c && c.width !== 300; }",
        timeout=40_000)
    page.wait_for_selector("#views[data-selected*='sidewalk_000']")
    expect(page.locator("[data-view='viser']")).to_have_attribute("data-available", "true")
    page.locator("details.views-box").scroll_into_view_if_needed()
    screenshot(page, "09-views")
    # another run: the server shows it as a new recording, and the pane opens it
    page.click("li[data-run='sidewalk_001'] button")
    page.wait_for_selector("#views[data-selected*='sidewalk_001']")
    page.wait_for_function(
        "old => { const f = document.querySelector(\"[data-view='rerun'] iframe\");"
        " return f && f.dataset.src !== old && f.dataset.src.includes('renderer=webgl'); }",
        arg=src)
