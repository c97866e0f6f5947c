"""Time to the first drawn prediction after opening a run, against the whole run's time.

A real server over a fresh copy of one sample run and the sample MultiNet (nothing cached),
real headless Chromium opening the run at frame 600 with the model chosen. Measured in the
page (performance.now() from navigation):

  first drawn   the steer plot draws the model's values (canvas[data-drawn] > 0): the frames
                around the playhead, which the page asks for first
  whole run     every frame predicted (the progress line gone): what the page waited for
                before progressive predictions, the baseline

Each open is a fresh server and cache; --engine int8 lets the int8 gate run first (it is
cached per checkpoint, so a second open predicts in int8).

    python benchmarks/first_prediction_bench.py [--repeats 2] [--frame 600] [--engine fp32]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

RUN = "sim-03-furtive-evening-expert"
MODEL = "multinet-sample"
FIRST = "() => Number(document.querySelector(\"canvas[data-plot='steer']\").dataset.drawn || 0) > 0"
WHOLE = "() => document.querySelector('[data-plots-progress]').dataset.waiting === '0'"


def _workspace(root: Path, all_runs: bool) -> Path:
    from viewer.workspace import sample_data_dir

    sample = sample_data_dir()
    for sub in ("runs", "models"):
        (root / sub).mkdir(parents=True)
    for run in sorted((sample / "runs").glob("*.h5")) if all_runs else [
            sample / "runs" / f"{RUN}.h5"]:
        shutil.copy(run, root / "runs")
    shutil.copy(sample / "models" / f"{MODEL}.safetensors", root / "models")
    return root


def _wait_int8(url: str, timeout: float = 900) -> str:
    import httpx

    deadline = time.monotonic() + timeout
    with httpx.Client(base_url=f"{url}/api/v1", timeout=60) as api:
        api.get(f"/runs/{RUN}/predictions", params={"model": MODEL})  # starts the gate
        while time.monotonic() < deadline:
            engine = api.get(f"/models/{MODEL}").json()["engine"]
            if engine["gate"] is not None:
                return engine["path"]
            time.sleep(2)
    raise SystemExit("the int8 gate did not finish")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--frame", type=int, default=600)
    p.add_argument("--engine", choices=("fp32", "int8"), default="fp32")
    args = p.parse_args()

    from playwright.sync_api import sync_playwright

    from tests.browser.conftest import CHROMIUM, CHROMIUM_FLAGS, VIEWPORT, _start, _stop

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        for k in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                ws = _workspace(Path(tmp) / "ws", all_runs=args.engine == "int8")
                server = _start(ws, 90, *(["--no-int8"] if args.engine == "fp32" else []))
                try:
                    engine = "fp32"
                    if args.engine == "int8":
                        engine = _wait_int8(server.url)
                        shutil.rmtree(ws / ".cache" / "predictions", ignore_errors=True)
                        _stop(server.proc)  # a fresh server: its memory cache empty too
                        server = _start(ws, 90)
                    page = browser.new_page(viewport=VIEWPORT)
                    page.goto(f"{server.url}/?run={RUN}&frame={args.frame}&models={MODEL}")
                    page.wait_for_function(FIRST, timeout=300_000, polling=20)
                    first = page.evaluate("performance.now()") / 1e3
                    page.wait_for_function(WHOLE, timeout=600_000, polling=50)
                    whole = page.evaluate("performance.now()") / 1e3
                    page.close()
                finally:
                    _stop(server.proc)
            print(f"open {k + 1} ({engine}): first drawn prediction {first:5.2f} s, whole run "
                  f"{whole:5.2f} s; first / whole = {first / whole:.2f}")
        browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
