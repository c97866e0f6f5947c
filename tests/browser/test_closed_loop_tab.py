"""The Evaluate tab's closed loop: launch a drive evaluation as a job, read its autonomy table
(the server's mean and 95% CI per model and mode), open a drive behind a number as a run."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.browser.conftest import Server, fresh_copy, open_page, serving


@pytest.fixture
def loop_server(workspace_template: Path,
                tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with serving(fresh_copy(workspace_template, tmp_path_factory, "closed-loop")) as s:
        yield s


@pytest.mark.timeout(1800)  # drives (and trains) on a loaded 2-core machine
def test_a_closed_loop_evaluation_from_the_evaluate_tab(page, loop_server: Server) -> None:  # noqa: ANN001
    open_page(page, loop_server)
    page.click("[role=tab][data-tab='evaluate']")
    form = page.locator("form[data-closed-loop]")
    form.locator("input[name=mode][value=follow]").uncheck()
    form.locator("input[name=mode][value=furtive]").uncheck()
    form.locator("select[name=route_set]").select_option("smoke")
    form.locator("input[name=name]").fill("tab-loop")
    form.locator("button[data-start-closed-loop]").click()
    card = page.locator("[data-eval-jobs] .job-card").first
    table = card.locator("table[data-autonomy-table='tab-loop']")
    table.wait_for(timeout=600_000)  # every chosen model and the constant, 2 routes x 5 s each
    assert card.get_attribute("data-state") == "succeeded"
    rows = table.locator("tbody tr")
    drivers = [rows.nth(i).get_attribute("data-model") for i in range(rows.count())]
    assert "constant" in drivers and len(drivers) >= 2
    with loop_server.api() as api:  # the table shows the server's figures, not the page's
        doc = api.get("/results/tab-loop/autonomy.json").json()
    for row in doc["summary"]:
        text = table.locator(f"tr[data-model='{row['model']}'] .autonomy-value").inner_text()
        assert text.startswith(f"{row['mean']:.1f}"), (row, text)
        if row["low"] is not None:
            assert f"[{row['low']:.1f}, {row['high']:.1f}]" in text
    links = table.locator("a[data-open-run]")
    assert links.count() == len(doc["drives"])  # each drive behind a number is a link
    run = links.first.get_attribute("data-open-run")
    assert run and run.startswith("drives--tab-loop--")
    links.first.click()
    page.wait_for_function(f"document.body.dataset.run === {run!r}")
    assert re.search(r"[?&]run=drives--tab-loop--", page.url)
