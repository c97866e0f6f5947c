"""Import and export from the page (issue 26), in real Chromium against a real server whose home
folder is a temporary one holding a LeRobot dataset lerobot itself wrote: the path box
completes under home, the mapping shows with its ranges and can be changed, the import runs as a
job and the run appears in the list; the Export tab writes .mcap and a LeRobot dataset as jobs
whose downloads are the real files. Paths outside home are refused by the server."""

from __future__ import annotations

import io
import json
import shutil
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.browser.conftest import Console, Server, _stop, new_context, open_page

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
JOB_TIMEOUT = 180_000


@pytest.fixture(scope="module")
def home_server(workspace_template: Path, tmp_path_factory) -> Iterator[tuple[Server, Path]]:
    from tests.integration.conftest import start_server

    root = tmp_path_factory.mktemp("home-server")
    home = root / "home"
    shutil.copytree(FIXTURES / "lerobot_v21", home / "data" / "lerobot_v21")
    (home / "data" / "outside").symlink_to("/etc")
    folder = root / "workspace"
    shutil.copytree(workspace_template, folder)
    s = start_server(folder, env={"HOME": str(home)}, timeout=240)
    yield Server(s.url, folder, s.proc), home
    _stop(s.proc)


@pytest.fixture
def home_page(browser, home_server) -> Iterator[object]:
    server, _ = home_server
    context = new_context(browser, viewport={"width": 1280, "height": 800}, accept_downloads=True)
    page = context.new_page()
    console = Console(server.url)
    page.on("console", console.on_console)
    page.on("pageerror", console.on_page_error)
    yield page
    context.close()
    assert not console.errors, f"errors in the browser console: {console.errors}"


def test_import_a_lerobot_dataset_from_the_page(home_page, home_server) -> None:
    page, (server, _home) = home_page, home_server
    open_page(page, server, "?run=sidewalk_001&frame=5")
    page.click("[role=tab][data-tab='import']")
    box = page.locator("[data-import-path]")
    box.fill("~/da")
    expect(page.locator("[data-import-completions] option[value='~/data/']")).to_have_count(1)
    box.fill("~/data/")
    expect(page.locator("[data-import-completions] option[value='~/data/lerobot_v21']")) \
        .to_have_count(1)
    # the link to /etc is inside home by name but not once resolved: never offered
    expect(page.locator("[data-import-completions] option[value^='~/data/outside']")) \
        .to_have_count(0)
    box.fill("~/data/lerobot_v21")
    page.click("[data-import-preview]")
    lines = page.locator("[data-import-lines]")
    expect(lines).to_contain_text("LeRobot v2.1, 20 fps")
    expect(lines).to_contain_text("steer: action:angle read as -1,1")
    steer = page.locator("[data-import-map] input[name='steer']")
    expect(steer).to_have_value("action:angle")
    page.fill("[data-import-map] input[name='episodes']", "1")  # a change to the mapping
    page.click("button[data-import]")
    card = page.locator("[data-import-jobs] .job-card").first
    expect(card).to_have_attribute("data-state", "succeeded", timeout=JOB_TIMEOUT)
    expect(page.locator("li[data-run='lerobot_v21_episode1']")).to_have_count(1)
    expect(page.locator("li[data-run='lerobot_v21_episode0']")).to_have_count(0)
    with server.api() as api:
        run = api.get("/runs/lerobot_v21_episode1").json()
        assert run["frames"] == 10, run


def test_the_server_refuses_paths_outside_home(home_server) -> None:
    server, home = home_server
    with server.api() as api:
        for path in ("/etc/", "~/data/outside/", "~/../"):
            r = api.get("/import/browse", params={"path": path})
            assert r.status_code == 422 and "outside your home" in r.json()["detail"], r.text
        r = api.post("/jobs", json={"kind": "import", "params": {
            "source": "lerobot", "path": "~/data/outside"}})
        assert r.status_code == 422 and "outside your home" in r.json()["detail"], r.text
        r = api.get("/import/preview", params={"path": "~/data/lerobot_v21"})
        assert r.status_code == 200 and r.json()["map"]["steer"] == "action:angle"


def _export(page, fmt: str) -> object:  # noqa: ANN001
    page.select_option("[data-export-format]", fmt)
    before = page.locator("[data-export-jobs] .job-card").count()
    page.click("button[data-export]")
    card = page.locator("[data-export-jobs] .job-card").first
    expect(page.locator("[data-export-jobs] .job-card")).to_have_count(before + 1)
    expect(card).to_have_attribute("data-state", "succeeded", timeout=JOB_TIMEOUT)
    return card.locator(".export-ready a")


def test_export_mcap_and_lerobot_from_the_page(home_page, home_server, tmp_path: Path) -> None:
    page, (server, _home) = home_page, home_server
    open_page(page, server, "?run=sidewalk_001&frame=5")
    page.click("[role=tab][data-tab='export']")
    link = _export(page, "mcap")
    with page.expect_download() as info:
        link.click()
    mcap = tmp_path / "x.mcap"
    info.value.save_as(mcap)
    assert mcap.read_bytes()[:8] == b"\x89MCAP0\r\n"
    from mcap.reader import make_reader

    with open(mcap, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/controls", "/camera/left/calibration", "/transform/car"} <= topics

    expect(page.locator("[data-export-option='lerobot']")).to_be_hidden()
    page.select_option("[data-export-format]", "lerobot")
    expect(page.locator("[data-export-option='lerobot']")).to_be_visible()
    page.select_option("[data-export-codec]", "h264")
    link = _export(page, "lerobot")
    with page.expect_download() as info:
        link.click()
    data = Path(info.value.path()).read_bytes()
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        info_json = json.loads(z.read("sidewalk_001.lerobot/meta/info.json"))
    assert info_json["total_frames"] == 240
    assert info_json["features"]["observation.images.left"]["info"]["video.codec"] == "h264"
    assert info_json["features"]["action"]["info"]["range"]["steer"] == [-1.0, 1.0]
    expect(page.locator("[data-exports] a[data-export-file='sidewalk_001.lerobot']")) \
        .to_have_count(1)
