"""Scrubbing with more plotted series: frames drawn per second during a drag on the timeline with
four series in each plot (ground truth and one model's steps 1, 5 and 10) against two (ground
truth and the model's step 1), in the same page on the same server, alternating, so a loaded
machine slows both alike. Real server, real headless Chromium, the browser tests' workspace.

    python benchmarks/plot_series_fps.py [--seconds 1.5] [--repeats 3]

Prints each drag's frames/s and paint time, then the ratio four/two (1.0: the extra series cost
nothing a person sees).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

LAYOUTS = {2: "", 4: "&steps=1,5,10"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.5, help="length of each drag")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    from playwright.sync_api import sync_playwright

    from tests.browser.conftest import CHROMIUM, CHROMIUM_FLAGS, VIEWPORT, _start, _stop, open_page
    from tests.browser.test_journey import DRAG_IN_PAGE
    from tests.browser.ui_workspace import make_workspace

    drag = DRAG_IN_PAGE.replace("1500", str(int(args.seconds * 1000)))
    fps: dict[int, list[float]] = {2: [], 4: []}
    with tempfile.TemporaryDirectory() as tmp:
        server = _start(make_workspace(Path(tmp)), 90, "--no-rerun", "--no-viser")
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
                page = browser.new_page(viewport=VIEWPORT)
                for k in range(args.repeats):
                    for n, extra in LAYOUTS.items():
                        query = f"?run=sidewalk_000&frame=10&models=multinet_s0{extra}"
                        open_page(page, server, query)
                        page.wait_for_selector("#tab-compare[data-scores='ready']",
                                               state="attached", timeout=300_000)
                        shown = page.get_attribute("canvas[data-plot='steer']", "data-series")
                        assert shown == str(n), (n, shown)
                        page.evaluate(drag)
                        f = float(page.get_attribute("#timeline canvas", "data-drag-fps"))
                        paint = float(page.get_attribute("body", "data-paint-ms"))
                        fps[n].append(f)
                        print(f"run {k + 1}: {n} series, scrub {f:5.1f} frames/s, "
                              f"paint {paint:.2f} ms")
                browser.close()
        finally:
            _stop(server.proc)
    two, four = statistics.median(fps[2]), statistics.median(fps[4])
    print(f"median: two series {two:.1f} frames/s, four series {four:.1f} frames/s, "
          f"ratio four/two {four / two:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
