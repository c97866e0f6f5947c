"""An experiment's result as a card in the Evaluate tab, shown on first open: the loss curves,
Table 2 with ΔLoss%, Table 3 (autonomy per kind and mode), the correlation and the scatter; the
numbers of Table 3 open the drives behind them as runs."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.browser.conftest import Server, open_page, serving
from tests.experiment_workspace import SMOKE_ARGS, make_experiment_workspace
from viewer.cli import main


@pytest.fixture(scope="module")
def card_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    ws = make_experiment_workspace(tmp_path_factory.mktemp("card") / "ws")
    assert main(["experiment", str(ws), *SMOKE_ARGS, "--name", "smoke"]) == 0
    other = ws / "results" / "aaa-evaluation"  # listed first: the card must still be shown
    other.mkdir()
    (other / "evaluation.csv").write_text("model,kind,epoch,split_fingerprint,direct,overall\n")
    with serving(ws) as s:
        yield s


@pytest.mark.timeout(1800)  # drives (and trains) on a loaded 2-core machine
def test_the_experiment_card_shows_on_first_open(page, card_server: Server) -> None:  # noqa: ANN001
    open_page(page, card_server)
    page.click("[role=tab][data-tab='evaluate']")
    view = page.locator("[data-result-view][data-result='smoke']")
    view.wait_for(timeout=60_000)
    doc = json.loads((Path(card_server.workspace) / "results" / "smoke" / "experiment.json")
                     .read_text())
    assert view.locator("table[data-result-table='mtl'] tbody tr").count() == 4  # 3 modes + all
    table3 = view.locator("table[data-result-table='autonomy']")
    rows = table3.locator("tbody tr")
    assert rows.count() == 3  # MultiNet, MTL, the constant reference
    mean = doc["autonomy"]["multinet"]["direct"][0]
    assert rows.nth(0).locator(".autonomy-value").first.inner_text().startswith(f"{mean:.1f}")
    assert view.locator("table[data-result-table='correlation'] tbody tr").count() == 3
    page.wait_for_function(  # the server's scatter PNG, loaded
        "() => { const i = document.querySelector(\"img[data-scatter='smoke']\");"
        " return i && i.complete && i.naturalWidth > 0; }")
    link = table3.locator("a[data-open-run]").first
    run = link.get_attribute("data-open-run")
    assert run and run.startswith("drives--smoke--")
    link.click()
    page.wait_for_function(f"document.body.dataset.run === {run!r}")
