"""What a new user hit in the browser (issue 17), each in real Chromium against a real server of
this module's own (it is stopped and restarted under the page, on the same port): frames and
requests recover after a restart with one offline banner, every form field is checked with a
message, Evaluate's results refresh and fit, the training chart's axes and legend stay apart,
the run list follows a label edit, the address's unknown model and far frame are said, progress
shows wherever predictions are awaited, the layout keeps the timeline in view at 1280x800 and
1920x1080, and the plots, speed and jump box work as peer viewers' do.

One server and one page serve the whole module (a page per test would cost seconds each).
"""

from __future__ import annotations

import random
import re
import shutil
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.browser.conftest import (
    VIEWPORT,
    Server,
    _need_chromium,
    _start,
    _stop,
    fresh_copy,
    screenshot,
    watched_page,
)

LONG_NAME = "dagger_live_2026-12-17_multinet_s0_corrections"
NETWORK_FAILURES = (r"ERR_CONNECTION_REFUSED|Failed to load resource|Failed to fetch"
                    r"|ERR_EMPTY_RESPONSE")


def _free_port_block() -> int:
    """A port P with P..P+3 free (serve puts Rerun and viser on P+1..P+3)."""
    for _ in range(200):
        port = random.randint(20000, 60000)
        socks = []
        try:
            for p in range(port, port + 4):
                s = socket.socket()
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return port
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no block of 4 free ports")


def _serve(workspace: Path, port: int, timeout: float = 90) -> Server:
    """The server on this port (its output to a log file, as every test server's)."""
    return _start(workspace, timeout, "--port", str(port))


@pytest.fixture(scope="module")
def own(workspace_template: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """This module's server; `test_*restart*` replaces its process, so the fixture holds a box."""
    _need_chromium()
    folder = fresh_copy(workspace_template, tmp_path_factory, "new-user")
    shutil.copy(folder / "runs" / "sidewalk_001.h5", folder / "runs" / f"{LONG_NAME}.h5")
    server = _serve(folder, _free_port_block())
    yield server
    _stop(server.proc)


@pytest.fixture(scope="module")
def ui(browser, own: Server) -> Iterator[object]:  # noqa: ANN001
    yield from watched_page(browser, own)


def goto(page, server: Server, query: str = "") -> None:  # noqa: ANN001
    page.set_viewport_size(VIEWPORT)
    page.goto(f"{server.url}/{query}")
    page.wait_for_selector("body[data-ready='true']")


def wait_exact(page, frame: int, timeout: float = 30_000) -> None:  # noqa: ANN001
    page.wait_for_selector(f"#moment[data-shown-frame='{frame}'][data-exact='true']",
                           timeout=timeout)


def jobs(server: Server) -> list[dict]:
    with server.api() as api:
        return api.get("/jobs").json()


# ------------------------------------------------------------------ bug 3 and 13 (job cards)

def test_every_field_of_the_forms_is_checked_with_a_message(ui, own: Server) -> None:  # noqa: ANN001
    page = ui
    goto(page, own, "?run=sidewalk_000&frame=30")
    page.click("[role=tab][data-tab='train']")
    page.click("#tab-train summary")
    page.fill("input[name=batch_size]", "-3")
    page.fill("input[name=lr]", "0")
    before = len(jobs(own))
    page.click("button[data-start-train]")
    batch = page.locator("[data-field-error='batch_size']")
    expect(batch).to_be_visible()
    expect(batch).to_have_text("Batch size must be a whole number from 1 to 4096, not -3")
    expect(page.locator("[data-field-error='lr']")).to_contain_text(
        "Learning rate (Adadelta) must be")
    expect(page.locator("input[name=batch_size]")).to_have_attribute("aria-invalid", "true")
    assert len(jobs(own)) == before, "a training started despite a bad batch size"
    # editing the field clears its message
    page.fill("input[name=batch_size]", "8")
    expect(batch).to_be_hidden()
    # the experiment form too (a confidence interval needs two trials)
    page.click("[role=tab][data-tab='evaluate']")
    page.fill("form[data-experiment] input[name=trials]", "1")
    page.fill("form[data-experiment] input[name=name]", "../up")
    page.click("button[data-start-experiment]")
    expect(page.locator("form[data-experiment] [data-field-error='trials']")).to_have_text(
        "Trials must be a whole number from 2 to 100, not 1")
    expect(page.locator("form[data-experiment] [data-field-error='name']")).to_contain_text(
        "“../up”")
    assert len(jobs(own)) == before
    # a good training starts, and its new card is brought into the panel's view (bug 13)
    page.fill("form[data-experiment] input[name=trials]", "3")
    page.fill("form[data-experiment] input[name=name]", "experiment")
    page.click("[role=tab][data-tab='train']")
    page.fill("input[name=lr]", "0.1")
    page.fill("input[name=epochs]", "1")
    page.fill("input[name=moments_per_epoch]", "8")
    page.fill("input[name=segment_frames]", "60")
    page.eval_on_selector("#panels", "p => { p.scrollTop = 0; }")
    page.click("button[data-start-train]")
    card = page.locator("[data-train-jobs] .job-card").first
    expect(card).to_be_visible()
    page.wait_for_function(
        """() => { const c = document.querySelector('[data-train-jobs] .job-card')
                     .getBoundingClientRect();
                   const p = document.querySelector('#panels').getBoundingClientRect();
                   return c.top >= p.top && c.top + 60 <= p.bottom; }""", timeout=5_000)
    page.click("[data-train-jobs] .job-card button[data-cancel]")
    page.wait_for_selector("[data-train-jobs] .job-card[data-state='cancelled'], "
                           "[data-train-jobs] .job-card[data-state='succeeded'], "
                           "[data-train-jobs] .job-card[data-state='failed']", timeout=60_000)


# ------------------------------------------------------------------ bug 5

CHART = """async () => {
  const { lineChart } = await import('/charts.js');
  const records = [{ epoch: 1, train_loss: 0.0123, val_loss: 0.0131 },
                   { epoch: 2, train_loss: 0.0101, val_loss: 0.0128 }];
  const svg = lineChart([
    { name: 'training loss', color: '#3f7fe0',
      points: records.map((r) => [r.epoch, r.train_loss]) },
    { name: 'validation loss', color: '#e0932b',
      points: records.map((r) => [r.epoch, r.val_loss]) },
  ], { xLabel: 'epoch', yLabel: 'MSE', width: 320, height: 150 });
  svg.id = 'chart-under-test';
  document.body.append(svg);
  const box = (e) => e.getBoundingClientRect();
  const meets = (a, b) => a.left < b.right && b.left < a.right
    && a.top < b.bottom && b.top < a.bottom;
  const texts = [...svg.querySelectorAll('text')];
  const label = texts.find((t) => t.textContent === 'MSE');
  const ticks = texts.filter((t) => t.classList.contains('chart-tick'));
  const xTicks = ticks.filter((t) => t.dataset.axis === 'x').map((t) => t.textContent);
  const legend = [...svg.querySelectorAll('text.chart-legend, rect')].map(box);
  const marks = [...svg.querySelectorAll('polyline, circle')].map(box);
  const out = {
    xTicks,
    labelOverTick: ticks.filter((t) => meets(box(label), box(t))).map((t) => t.textContent),
    legendOverLine: legend.some((l) => marks.some((m) => meets(l, m))),
  };
  svg.remove();
  return out;
}"""


def test_the_training_chart_keeps_label_legend_and_ticks_apart(ui, own: Server) -> None:  # noqa: ANN001
    page = ui
    goto(page, own)
    got = page.evaluate(CHART)
    assert got["xTicks"] == ["1", "2"], f"a 2-epoch run gets ticks {got['xTicks']}"
    assert got["labelOverTick"] == [], f"the axis label overlaps ticks {got['labelOverTick']}"
    assert not got["legendOverLine"], "the legend covers a line"


# ------------------------------------------------------------------ bug 8

def test_an_unknown_model_and_a_far_frame_in_the_address_are_said(ui, own: Server) -> None:  # noqa: ANN001
    page = ui
    goto(page, own, "?run=sidewalk_000&frame=9999&models=nope")
    notices = page.locator("[data-toast='notice']")
    expect(notices.filter(has_text="“nope”")).to_be_visible()
    expect(notices.filter(has_text="frame 9999")).to_contain_text("showing frame 359")
    wait_exact(page, 359)
    page.click("[role=tab][data-tab='compare']")
    # no model silently unticked with nothing in its place: the defaults are ticked
    expect(page.locator(".model-choice input:checked")).to_have_count(2)
    expect(page.locator("[data-toast='error']")).to_have_count(0)
    # nonsense is said too, not read as frame 0 without a word
    goto(page, own, "?run=sidewalk_000&frame=-4&split=test")
    expect(page.locator("[data-toast='notice']")).to_contain_text(
        "the address's frame “-4” (not a frame number) and split “test” (not val, train or all)"
        " was ignored")
    wait_exact(page, 0)


# ------------------------------------------------------------------ bug 6 and 12

WATCH_PROGRESS = """() => {
  window.__seen = { labels: 0, plots: 0 };
  const watch = (sel, key) => new MutationObserver(() => {
    if (document.querySelector(`${sel} [data-computing]`)) window.__seen[key] += 1;
  }).observe(document.querySelector(sel), { childList: true, subtree: true });
  watch('[data-labels-predictions]', 'labels');
  watch('[data-plots-progress]', 'plots');
}"""


def test_a_label_edit_updates_the_run_list_and_shows_prediction_progress(ui, own: Server) -> None:  # noqa: ANN001
    page = ui
    goto(page, own, "?run=sidewalk_001&frame=0")
    wait_exact(page, 0)
    bar = page.locator("li[data-run='sidewalk_001'] .mode-bar")
    before = bar.get_attribute("title")
    assert before.startswith("direct 33%"), before
    page.keyboard.press("[")
    page.fill("form[data-jump] input", "79")  # the jump box, then the range's end at the playhead
    page.press("form[data-jump] input", "Enter")
    wait_exact(page, 79)
    page.keyboard.press("]")
    page.evaluate(WATCH_PROGRESS)
    page.keyboard.press("3")  # furtive
    expect(page.locator("[data-labels-status]")).to_contain_text("saved: frames 0–79 are furtive")
    expect(bar).not_to_have_attribute("title", before)
    expect(bar).to_have_attribute("title", re.compile(r"^follow 33%, furtive 67%"))
    # MultiNet's predictions are computed again: the Labels tab and the plots said so
    page.wait_for_function("window.__seen.labels > 0 && window.__seen.plots > 0", timeout=30_000)
    page.wait_for_selector("[data-plots-progress][data-waiting='0']", state="attached",
                           timeout=120_000)


# ------------------------------------------------------------------ bug 4

def test_evaluate_shows_its_results_when_done_and_they_fit(ui, own: Server) -> None:  # noqa: ANN001
    page = ui
    goto(page, own, "?run=sidewalk_000&frame=30")
    page.click("[role=tab][data-tab='evaluate']")
    expect(page.locator("select[data-results]")).to_have_value("")
    page.click("button[data-start-evaluation]")
    page.wait_for_selector("[data-eval-jobs] .job-card[data-state='succeeded']", timeout=180_000)
    expect(page.locator("select[data-results]")).to_have_value("evaluation")
    table = page.locator("[data-result-view] table[data-result-table='evaluation.csv']")
    expect(table).to_be_visible()
    heads = table.locator("thead th").all_inner_texts()
    assert "split_fingerprint" not in heads, heads
    assert [h.strip() for h in heads[-4:]] == ["direct", "follow", "furtive", "overall"], heads
    ratios = page.locator("[data-result-view] table[data-result-table='evaluation.csv#ratio']")
    expect(ratios).to_be_visible()  # evaluate's <mode>_ratio: each mode's loss / its constant
    assert [h.strip() for h in ratios.locator("thead th").all_inner_texts()][-3:] == [
        "direct", "follow", "furtive"]
    fits = page.eval_on_selector(
        "[data-result-view] table[data-result-table='evaluation.csv']",
        "t => { const p = document.querySelector('#panels').getBoundingClientRect();"
        " const r = t.getBoundingClientRect(); return [r.right, p.right]; }")
    assert fits[0] <= fits[1], (
        f"the per-mode columns are cut off: table ends at {fits[0]}, panel at {fits[1]}")
    table.scroll_into_view_if_needed()
    screenshot(page, "15-evaluated")


# ------------------------------------------------------------------ peer expectations

def test_plots_zoom_pan_and_read_out_and_playback_has_a_speed(ui, own: Server) -> None:  # noqa: ANN001
    page = ui
    goto(page, own, "?run=sidewalk_000&frame=180")
    wait_exact(page, 180)
    plots = page.locator("#plots")
    page.select_option("select[data-plot-window]", "2")
    expect(plots).to_have_attribute("data-window", "2")
    canvas = page.locator("canvas[data-plot='steer']")
    box = canvas.bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.wheel(0, 200)  # zoom out
    page.wait_for_function("Number(document.querySelector('#plots').dataset.window) > 2")
    readout = page.locator("[data-plot-readout]")
    expect(readout).to_contain_text(
        re.compile(r"frame 1\d\d · \d+\.\d\d s · steer: truth 0\.\d{3}"))
    page.mouse.down()
    page.mouse.move(cx + 150, cy, steps=5)
    page.mouse.up()
    assert int(plots.get_attribute("data-pan")) < 0, "dragging right shows earlier frames"
    canvas.dblclick()
    expect(plots).to_have_attribute("data-pan", "0")
    page.select_option("select[data-plot-window]", "0")
    expect(plots).to_have_attribute("data-window", "0")
    # the jump box: a time, and a place outside the run said, not clamped
    page.fill("form[data-jump] input", "4.5s")
    page.press("form[data-jump] input", "Enter")
    wait_exact(page, 135)
    page.fill("form[data-jump] input", "999")
    page.press("form[data-jump] input", "Enter")
    expect(page.locator("[data-jump-error]")).to_contain_text("outside this run: frames 0–359")
    assert page.get_attribute("#timeline .timeline-canvas", "data-frame") == "135"
    # 4x plays four times as many frames a second as 1x (the frame follows the clock); a ratio
    # of two rates in one page, so a loaded machine slows both (how fast: benchmarks/scrub_fps.py)
    rates = {speed: _play_rate(page, speed, frames) for speed, frames in (("1", 30), ("4", 90))}
    print(f"playback: {rates} frames/s at 1x and 4x")
    assert rates["4"] / rates["1"] > 2.5, rates
    page.select_option("select[data-speed]", "1")


def _play_rate(page, speed: str, frames: int) -> float:  # noqa: ANN001
    """Frames a second of page time the playhead advanced while playing `frames` at `speed`."""
    page.select_option("select[data-speed]", speed)
    return page.evaluate("""(frames) => new Promise((done) => {
      const canvas = document.querySelector('#timeline .timeline-canvas');
      const start = Number(canvas.dataset.frame);
      const t0 = performance.now();
      document.querySelector('button[data-play]').click();
      const check = () => {
        const now = Number(canvas.dataset.frame);
        if (now >= start + frames) {
          document.querySelector('button[data-play]').click();
          done((now - start) / ((performance.now() - t0) / 1000));
        } else requestAnimationFrame(check);
      };
      requestAnimationFrame(check);
    })""", frames)


# ------------------------------------------------------------------ bug 13

NAME_BREAKS = """(name) => {
  const el = document.querySelector(`li[data-run="${name}"] .run-name`);
  const walker = document.createTreeWalker(el, NodeFilter.SHOW_TEXT);
  const chars = [];
  for (let n = walker.nextNode(); n; n = walker.nextNode()) {
    for (let i = 0; i < n.length; i += 1) {
      const r = document.createRange();
      r.setStart(n, i); r.setEnd(n, i + 1);
      chars.push([n.data[i], r.getBoundingClientRect().top]);
    }
  }
  const breaks = [];
  for (let i = 1; i < chars.length; i += 1) {
    if (chars[i][1] > chars[i - 1][1] + 2) breaks.push(chars[i - 1][0]);
  }
  return breaks;
}"""


@pytest.mark.parametrize("size", [(1280, 800), (1920, 1080)], ids=["1280x800", "1920x1080"])
def test_the_layout_keeps_the_timeline_in_view(ui, own: Server, size: tuple[int, int]) -> None:  # noqa: ANN001
    page = ui
    goto(page, own, "?run=sidewalk_000&frame=120")
    width, height = size
    page.set_viewport_size({"width": width, "height": height})
    wait_exact(page, 120)
    page.wait_for_selector("#moment[data-paths='drawn']")
    boxes = page.evaluate("""() => Object.fromEntries(
      ['#timeline', '#moment', '#plots', '.images', '#runs', '#panels']
      .map((s) => [s, document.querySelector(s).getBoundingClientRect().toJSON()]))""")
    bottom = boxes["#timeline"]["bottom"]
    assert bottom <= height, f"the timeline ends at {bottom} of {height}"
    assert boxes[".images"]["bottom"] <= boxes["#moment"]["bottom"] + 1, "images spill out"
    assert boxes["#plots"]["bottom"] <= boxes["#timeline"]["top"], "the plots run into the timeline"
    assert boxes[".images"]["width"] >= 0.4 * width, "the images are smaller than they need be"
    breaks = page.evaluate(NAME_BREAKS, LONG_NAME)
    assert breaks, "the long run name should need more than one line in the 220 px list"
    assert set(breaks) <= set("_-."), f"a run name breaks mid-word after {breaks}"
    screenshot(page, f"13-layout-{width}x{height}")
    page.set_viewport_size(VIEWPORT)


# ------------------------------------------------------------------ bugs 1 and 2 (last: restarts)

def test_frames_and_requests_recover_after_the_server_restarts(ui, own: Server) -> None:  # noqa: ANN001
    page = ui
    page.console.allow(NETWORK_FAILURES)  # type: ignore[attr-defined]
    goto(page, own, "?run=sidewalk_000&frame=100")
    wait_exact(page, 100)
    page.wait_for_selector("[data-plots-progress][data-waiting='0']", state="attached",
                           timeout=120_000)
    port = int(own.url.rsplit(":", 1)[1])
    _stop(own.proc)
    for _ in range(5):
        page.keyboard.press("Shift+ArrowRight")
    page.click("[role=tab][data-tab='evaluate']")
    page.click("button[data-refresh-results]")
    page.wait_for_selector("body[data-offline='true']")
    expect(page.locator("#offline")).to_be_visible()
    expect(page.locator("#offline")).to_contain_text("does not answer")
    expect(page.locator("[data-toast='error']")).to_have_count(0)  # one state, not a toast each
    restarted = _serve(own.workspace, port)
    own.proc = restarted.proc
    page.wait_for_selector("body:not([data-offline])", timeout=30_000)
    expect(page.locator("#offline")).to_be_hidden()
    wait_exact(page, 150)  # the frames that failed are asked again
    for frame in (140, 130, 120):
        page.keyboard.press("Shift+ArrowLeft")
        wait_exact(page, frame)
    # what else failed is asked again: the predictions are drawn, the results listed
    page.wait_for_selector("[data-plots-progress][data-waiting='0']", state="attached")
    expect(page.locator("[data-plots-error]")).to_have_attribute("data-failed", "0")
    expect(page.locator("select[data-results]")).to_have_value("evaluation")
    expect(page.locator("[data-toast='error']")).to_have_count(0)
    page.console.allowed.clear()  # type: ignore[attr-defined]
