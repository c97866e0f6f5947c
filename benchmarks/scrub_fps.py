"""Scrubbing speed of the web page: frames drawn per second during a drag on the timeline, against
the browser's own animation-frame rate measured in the same page (the baseline: what a page that
draws nothing gets). Real server, real headless Chromium, the browser tests' small workspace.

    python benchmarks/scrub_fps.py [--seconds 3] [--repeats 3]

Prints frames/s drawn, the baseline, their ratio and the mean paint time. On a loaded machine
both numbers drop together; the ratio says whether the page itself keeps up.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BASELINE = """async (ms) => {
  const t0 = performance.now(); let n = 0;
  await new Promise((done) => {
    const f = (now) => { n += 1; if (now - t0 < ms) requestAnimationFrame(f); else done(); };
    requestAnimationFrame(f);
  });
  return n / ((performance.now() - t0) / 1000);
}"""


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
    with tempfile.TemporaryDirectory() as tmp:
        server = _start(make_workspace(Path(tmp)))
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
                page = browser.new_page(viewport=VIEWPORT)
                open_page(page, server)
                for k in range(args.repeats):
                    base = page.evaluate(BASELINE, int(args.seconds * 1000))
                    page.evaluate(drag)
                    fps = float(page.get_attribute("#timeline canvas", "data-drag-fps"))
                    paint = float(page.get_attribute("body", "data-paint-ms"))
                    print(f"run {k + 1}: scrub {fps:5.1f} frames/s, baseline (empty rAF loop) "
                          f"{base:5.1f} frames/s, ratio {fps / base:4.2f}, paint {paint:.2f} ms")
                browser.close()
        finally:
            _stop(server.proc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
