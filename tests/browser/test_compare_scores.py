"""The Compare tab draws the server's numbers: in real Chromium against a real server over a
sample run and the sample models, the per-mode losses read from the page are exactly the API's
`/scores` for the validation split, and switching the split shows the API's numbers for that
split. A model that cannot predict the run (it lacks the run's mode) is named once with the
server's reason, in the Compare status and under the plots, and the other models are scored.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import expect

from tests.browser.conftest import Server, empty_workspace, screenshot, serving, watched_page

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"
RUN = "sim-01-direct-day-expert"
MODELS = ["multinet-sample", "mtl-sample"]
BROKEN = "multinet-follow-furtive"  # trained for follow and furtive only: cannot drive direct


def _write_broken_model(folder: Path) -> None:
    """A real MultiNet checkpoint whose modes are follow and furtive (the run is direct)."""
    import torch

    from multinet.checkpoints import save_checkpoint
    from multinet.nets import NetConfig, build_net

    torch.manual_seed(0)
    net = build_net(NetConfig(kind="multinet", mode_names=("follow", "furtive")))
    save_checkpoint(folder / f"{BROKEN}.safetensors", net,
                    {"kind": "multinet", "modes": ["follow", "furtive"], "epoch": 1})


@pytest.fixture(scope="module")
def sample_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = empty_workspace(tmp_path_factory, "compare")
    shutil.copy(SAMPLE / "runs" / f"{RUN}.h5", root / "runs")
    for model in (SAMPLE / "models").glob("*.safetensors"):
        shutil.copy(model, root / "models")
    _write_broken_model(root / "models")
    with serving(root) as server:
        yield server


@pytest.fixture
def sample_page(browser, sample_server: Server) -> Iterator[object]:  # noqa: ANN001
    # the broken model's 422 is provoked on purpose; Chromium logs every failed fetch
    yield from watched_page(browser, sample_server, allow=[r"status of 422"])


def api_scores(server: Server, models: list[str], split: str, timeout_s: float = 240) -> dict:
    """The server's scores, polled through its 202s."""
    deadline = time.monotonic() + timeout_s
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60) as api:
        while True:
            r = api.get(f"/runs/{RUN}/scores", params={"models": ",".join(models), "split": split})
            if r.status_code == 200:
                return r.json()
            assert r.status_code == 202, r.text
            assert time.monotonic() < deadline, f"scores for {split} never came: {r.text}"
            time.sleep(0.5)


def page_losses(page) -> dict[tuple[str, str], str]:  # noqa: ANN001
    """{(mode, model): the full number the cell holds} of the Compare table."""
    cells = page.eval_on_selector_all(
        "[data-error-table] td[data-model]",
        "tds => tds.map(td => [td.closest('tr').dataset.mode, td.dataset.model, td.dataset.loss,"
        " td.textContent])")
    out = {}
    for mode, model, loss, text in cells:
        out[(mode, model)] = loss
        expected = "–" if loss == "" else f"{float(loss):.4f}"
        assert text == expected, (mode, model, loss, text)
    return out


def assert_page_shows(page, scores: dict) -> None:  # noqa: ANN001
    shown = page_losses(page)
    expected = {}
    for model, m in scores["models"].items():
        for mode in [*scores["modes"], "all"]:
            loss = m["losses"][mode]["loss"]
            expected[(mode, model)] = "" if loss is None else loss
    assert set(shown) == set(expected)
    for key, value in expected.items():
        got = shown[key]
        assert (got == "" and value == "") or float(got) == value, (key, got, value)


def test_compare_shows_the_servers_scores_for_each_split(
    sample_page, sample_server: Server
) -> None:
    page = sample_page
    page.goto(f"{sample_server.url}/?run={RUN}&frame=120&models={','.join(MODELS)}")
    page.wait_for_selector("body[data-ready='true']")
    page.click("[role=tab][data-tab='compare']")
    expect(page.locator("select[data-split]")).to_have_value("val")
    page.wait_for_selector("[data-error-table][data-split='val'] td[data-model]", timeout=240_000)
    val = api_scores(sample_server, MODELS, "val")
    assert val["models"]["multinet-sample"]["losses"]["all"]["n"] > 0, val
    assert_page_shows(page, val)
    # ΔLoss % is the server's too (one MultiNet and one MTL model are compared)
    delta = page.get_attribute("[data-error-table] tr[data-mode='all'] td[data-delta]",
                               "data-delta")
    assert float(delta) == val["delta_loss_percent"]["all"]
    page.locator("#tab-compare").scroll_into_view_if_needed()
    screenshot(page, "10-compare-validation")

    for split in ("train", "all"):
        page.select_option("select[data-split]", split)
        page.wait_for_selector(f"[data-error-table][data-split='{split}'] td[data-model]",
                               timeout=60_000)
        scores = api_scores(sample_server, MODELS, split)
        assert scores["models"]["multinet-sample"]["losses"]["all"]["n"] > 0
        assert_page_shows(page, scores)
        expect(page.locator("[data-split-name]")).to_have_text(
            {"train": "train", "all": "all"}[split])
    page.wait_for_function("location.search.includes('split=all')")

    # the worst moment is the server's worst of all compared models, and says which model
    every = [w for m in scores["models"].values() for w in m["worst"]]
    worst = max(every, key=lambda w: w["error"])
    page.click("button[data-jump='worst']")
    expect(page.locator("[data-jump-status]")).to_contain_text(
        f"worst moment 1 of {len(every)}: "
        f"frame {worst['frame']}, {worst['model']}")
    page.wait_for_selector(f"#moment[data-shown-frame='{worst['frame']}']")
    top = scores["disagreement"]["top"][0]
    page.click("button[data-jump='disagree']")
    expect(page.locator("[data-jump-status]")).to_contain_text(
        f"largest disagreement 1 of {len(scores['disagreement']['top'])}: frame {top['frame']}")
    page.wait_for_selector(f"#moment[data-shown-frame='{top['frame']}'][data-exact='true']")
    screenshot(page, "11-compare-all")
    # the split is in the address: a reload shows the same numbers
    page.reload()
    page.wait_for_selector("body[data-ready='true']")
    expect(page.locator("select[data-split]")).to_have_value("all")
    page.click("[role=tab][data-tab='compare']")
    page.wait_for_selector("[data-error-table][data-split='all'] td[data-model]", timeout=60_000)
    assert_page_shows(page, scores)


def test_a_model_that_cannot_predict_is_named_once_and_the_others_are_scored(
    sample_page, sample_server: Server
) -> None:
    page = sample_page
    page.goto(f"{sample_server.url}/?run={RUN}&frame=60&models=multinet-sample,{BROKEN}")
    page.wait_for_selector("body[data-ready='true']")
    page.click("[role=tab][data-tab='compare']")
    failed = page.locator(f"[data-compare-status] [data-failed='{BROKEN}']")
    expect(failed).to_have_count(1, timeout=240_000)
    expect(failed).to_contain_text("direct")  # the reason names the mode the model lacks
    expect(page.locator("[data-compare-status] [data-computing]")).to_have_count(0)
    expect(page.locator("[data-plots-error]")).to_have_attribute("data-failed", "1")
    expect(page.locator("[data-plots-error]")).to_contain_text(BROKEN)
    # the model that can predict is still scored, alone
    page.wait_for_selector("[data-error-table][data-split='val'] td[data-model='multinet-sample']",
                           timeout=120_000)
    expect(page.locator("[data-error-table] td[data-model]")).to_have_count(4)
    assert_page_shows(page, api_scores(sample_server, ["multinet-sample"], "val"))
    # the failure is shown once: no spinner, no toast, no repeat
    expect(failed).to_have_count(1)
    expect(page.locator("[data-toast='error']")).to_have_count(0)
    screenshot(page, "12-compare-failed-model")


def _rgb(hex_color: str) -> str:
    r, g, b = (int(hex_color[i:i + 2], 16) for i in (1, 3, 5))
    return f"rgb({r}, {g}, {b})"


def test_the_page_draws_with_the_servers_palette(sample_page, sample_server: Server) -> None:
    page = sample_page
    with httpx.Client(base_url=f"{sample_server.url}/api/v1", timeout=30) as api:
        palette = api.get("/palette").json()
        colors = {m["name"]: m["color"] for m in api.get("/models").json()}
    page.goto(f"{sample_server.url}/?run={RUN}&frame=60&models={','.join(MODELS)}")
    page.wait_for_selector("body[data-ready='true'][data-palette='server']")
    css = page.evaluate("getComputedStyle(document.documentElement).getPropertyValue("
                        "'--ground-truth').trim()")
    assert css == palette["ground_truth"]
    legend = page.eval_on_selector_all(
        "[data-legend] .legend-item",
        "items => items.map(i => [i.textContent, getComputedStyle(i.querySelector('i'))"
        ".backgroundColor])")
    assert legend == [["ground truth", _rgb(palette["ground_truth"])],
                      *[[m, _rgb(colors[m])] for m in MODELS]]
    page.click("[role=tab][data-tab='compare']")
    page.wait_for_selector("[data-error-table][data-split='val'] td[data-model]", timeout=120_000)
    heads = page.eval_on_selector_all(
        "[data-error-table] thead th .swatch", "s => s.map(e => e.style.background)")
    assert heads[:2] == [_rgb(colors[m]) for m in MODELS]
    direct = page.eval_on_selector(
        "[data-error-table] tr[data-mode='direct'] th .swatch", "e => e.style.background")
    assert direct == _rgb(palette["behavioral"]["direct"])
