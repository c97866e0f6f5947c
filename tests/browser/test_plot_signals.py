"""The plot panel's added signals (issue 27, item 3), in real Chromium against a real server over
real runs and the shipped sample models: the run's recorded speed (m/s), the two compared models'
disagreement and the first model's mode sensitivity (m) are added like the error plot, drawn from
the server's own numbers (the readout shows them), with the series chips, fit y, the shared
crosshair and the address working on them; the lane and the plot share one sensitivity answer;
a run that records no speed says so and offers no speed plot."""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.browser.conftest import (
    Server,
    empty_workspace,
    open_page,
    screenshot,
    serving,
    watched_page,
)
from tests.browser.ui_workspace import copy_sample_frames, write_run

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"
SOURCE = "sim-04-direct-then-furtive-night-expert"
RUN, FLAT = "moving", "flat"  # a simulated run that records its speed; one that does not
N, START = 150, 400  # 2.6 m/s slowing to 0.75 m/s: direct, then furtive from frame 480
MODELS = "multinet-sample,mtl-sample"
ADDED = ["speed", "disagreement", "sensitivity"]


@pytest.fixture(scope="module")
def signals_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = empty_workspace(tmp_path_factory, "plot-signals")
    copy_sample_frames(SAMPLE / "runs" / f"{SOURCE}.h5", root / "runs" / f"{RUN}.h5", N, START,
                       speed=True)
    write_run(root / "runs" / f"{FLAT}.h5", 90, autonomous=False, seed=3)
    for f in (SAMPLE / "models").glob("m*-sample*.safetensors"):
        shutil.copy(f, root / "models")
    with serving(root, "--no-rerun", "--no-viser") as server:
        yield server


@pytest.fixture
def signals_page(browser, signals_server: Server) -> Iterator[object]:  # noqa: ANN001
    yield from watched_page(browser, signals_server)


def plot(name: str) -> str:
    return f"canvas[data-plot='{name}']"


def drawn(page, name: str) -> None:  # noqa: ANN001
    """Wait until the plot holds the server's series and draws some of it."""
    page.wait_for_selector(f"{plot(name)}[data-state='ready']", timeout=300_000)
    page.wait_for_function(f"Number(document.querySelector(\"{plot(name)}\").dataset.drawn) > 0")


def y_range(page, name: str) -> tuple[float, float]:  # noqa: ANN001
    lo, hi = page.get_attribute(plot(name), "data-y").split(",")
    return float(lo), float(hi)


def read(readout: str, what: str) -> float:
    return float(re.search(rf"{what}: ([-0-9.e+]+)", readout).group(1))


def test_speed_disagreement_and_sensitivity_plots(signals_page, signals_server: Server) -> None:  # noqa: ANN001
    page = signals_page
    sensitivity_answers = []
    page.on("response", lambda r: sensitivity_answers.append(r.url)
            if "/sensitivity?" in r.url and r.status == 200 else None)
    open_page(page, signals_server, f"?run={RUN}&frame=75&models={MODELS}")
    for name in ADDED:
        expect(page.locator(plot(name))).to_have_count(0)
        page.check(f"[data-plot-panel='{name}']")
    for name in ADDED:
        drawn(page, name)
    expect(page.locator(f"{plot('sensitivity')}")).to_have_attribute("aria-label", re.compile(
        r"multinet-sample · metres between its modes"))

    with signals_server.api() as api:
        speed = api.get(f"/runs/{RUN}/signals").json()["speed"]
        scores = api.get(f"/runs/{RUN}/scores", params={"models": MODELS, "split": "val"}).json()
        sens = api.get(f"/runs/{RUN}/sensitivity", params={"model": "multinet-sample"}).json()
    lo, hi = y_range(page, "speed")
    assert lo <= 0 < min(speed) and max(speed[40:110]) <= hi, (lo, hi)  # from 0 without fit y

    box = page.locator(plot("speed")).bounding_box()  # the crosshair and readout read them all
    page.mouse.move(box["x"] + box["width"] * 0.7, box["y"] + box["height"] / 2)
    readout = page.locator("[data-plot-readout]")
    expect(readout).to_contain_text("sensitivity:")
    frame = int(readout.get_attribute("data-frame"))
    text = readout.text_content()
    assert "m/s" in text
    # 3 significant digits of the server's own numbers (the page computes none of them)
    assert read(text, "speed") == pytest.approx(speed[frame], rel=6e-3)
    assert read(text, "disagreement") == pytest.approx(scores["disagreement"]["values"][frame],
                                                       rel=6e-3)
    assert read(text, "sensitivity") == pytest.approx(sens["max_m"][frame], rel=6e-3, abs=1e-6)
    expect(page.locator("#timeline .timeline-canvas")).to_have_attribute("data-hover", str(frame))

    page.click("[data-plot-series] [data-series='speed']")  # a chip hides the series
    expect(page.locator(plot("speed"))).to_have_attribute("data-series", "0")
    page.click("[data-plot-series] [data-series='speed']")
    expect(page.locator(plot("speed"))).to_have_attribute("data-series", "1")
    page.check("[data-plot-fit]")  # fit y: the speed no longer starts at 0
    page.wait_for_function(f"Number(document.querySelector(\"{plot('speed')}\")"
                           ".dataset.y.split(',')[0]) > 0")

    page.check("[data-counterfactual-toggle]")  # the lane shows the plot's answer
    page.wait_for_selector("canvas[data-sensitivity-lane][data-lane-state='ready']")
    expect(page.locator("canvas[data-sensitivity-lane]")).to_have_attribute("data-frames", str(N))
    assert len(sensitivity_answers) == 1, sensitivity_answers  # asked once, for both
    page.uncheck("[data-counterfactual-toggle]")
    box = page.locator(plot("disagreement")).bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.62, box["y"] + box["height"] / 2)
    expect(readout).to_contain_text("sensitivity:")
    screenshot(page, "52-plot-signals-1280x800")
    page.set_viewport_size({"width": 1920, "height": 1080})
    page.wait_for_function(f"document.querySelector(\"{plot('speed')}\").width > 1100")
    box = page.locator(plot("disagreement")).bounding_box()
    page.mouse.move(box["x"] + box["width"] * 0.62, box["y"] + box["height"] / 2)
    expect(readout).to_contain_text("sensitivity:")
    screenshot(page, "52-plot-signals-1920x1080")
    page.set_viewport_size({"width": 1280, "height": 800})

    expect(page).to_have_url(re.compile(r"plots=steer%2Cmotor%2Cspeed%2Cdisagreement%2C"
                                        r"sensitivity"), timeout=30_000)
    page.goto(re.sub(r"frame=\d+", "frame=40", page.url.replace(f"run={RUN}", f"run={FLAT}")))
    page.wait_for_selector(f"body[data-ready='true'][data-run='{FLAT}']")
    toggle = page.locator("[data-plot-panel='speed']")
    expect(toggle).to_be_disabled()
    expect(page.locator("label[data-unavailable='true']")).to_have_text("no speed recorded")
    expect(page.locator(plot("speed"))).to_have_count(0)  # no empty plot for a missing signal
    drawn(page, "disagreement")  # the others stay, for this run
    expect(page.locator("[data-plot-panel='disagreement']")).to_be_checked()
