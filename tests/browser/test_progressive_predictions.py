"""Progressive predictions in real Chromium: a run opened at frame 600 draws the model's values
around the playhead while the server is still computing the rest of the run (the page asks for
the playhead's window first), and then the whole run."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.browser import conftest as ui

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"
RUN = "sim-03-furtive-evening-expert"
MODEL = "multinet-sample"

# one snapshot of the page: the steer plot draws model values while the model still computes
DRAWN_WHILE_COMPUTING = """() => {
  const canvas = document.querySelector("canvas[data-plot='steer']");
  const pending = document.querySelector(
    "[data-plots-progress] [data-computing='multinet-sample']");
  const drawn = Number(canvas && canvas.dataset.drawn || 0);
  return drawn > 0 && pending && Number(pending.dataset.progress) < 1
    ? { drawn, progress: Number(pending.dataset.progress) } : null;
}"""


@pytest.fixture(scope="module")
def sample_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ui.Server]:
    ui._need_chromium()
    root = tmp_path_factory.mktemp("progressive") / "workspace"
    for source in (SAMPLE / "runs" / f"{RUN}.h5", SAMPLE / "models" / f"{MODEL}.safetensors"):
        (root / source.parent.name).mkdir(parents=True)
        shutil.copy(source, root / source.parent.name)  # the server makes the other folders
    with ui.serving(root, "--no-int8") as server:  # fp32: the slower engine, the longer wait
        yield server


def test_predictions_near_the_playhead_are_drawn_before_the_run_is_done(
    browser, sample_server: ui.Server  # noqa: ANN001
) -> None:
    context = ui.new_context(browser, viewport=ui.VIEWPORT)
    page = context.new_page()
    console = ui.Console(sample_server.url)
    page.on("console", console.on_console)
    page.on("pageerror", console.on_page_error)
    page.goto(f"{sample_server.url}/?run={RUN}&frame=600&models={MODEL}")
    page.wait_for_selector("body[data-ready='true']", timeout=60_000)
    seen = page.wait_for_function(DRAWN_WHILE_COMPUTING, timeout=60_000, polling=50).json_value()
    assert seen["drawn"] > 0 and seen["progress"] < 1, seen
    ui.screenshot(page, "30-progressive-predictions")
    # then the whole run: the progress line goes, the plot keeps drawing
    page.wait_for_selector("[data-plots-progress][data-waiting='0']", state="attached",
                           timeout=240_000)
    drawn = int(page.get_attribute("canvas[data-plot='steer']", "data-drawn") or 0)
    assert drawn >= seen["drawn"]
    context.close()
    assert not console.errors, f"errors in the browser console: {console.errors}"
