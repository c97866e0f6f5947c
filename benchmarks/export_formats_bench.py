"""Time `export mcap` and `export donkeycar` against the .rrd export and a plain frame read.

    python benchmarks/export_formats_bench.py [--frames 3000] [--models 1] [--keep DIR]

Makes the textured JPEG run of export_bench.py, then in this one process times:
  baseline   reading every stored JPEG frame of both cameras (`Run.jpeg`);
  rrd        `export_rrd` with `--models` models' (N, 20) predictions;
  mcap       `multinet.exporters.mcap.export` with the same predictions (paths as PosesInFrame);
  donkeycar  `multinet.exporters.donkeycar.export` (left frames, no predictions);
  lerobot    `multinet.exporters.lerobot.export_lerobot`, each codec (both cameras as video).
Prints seconds and each ratio against the baseline.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from export_bench import bench_inputs, read_frames  # noqa: E402

from multinet.exporters import ExportRequest  # noqa: E402
from multinet.exporters import donkeycar as donkeycar_export  # noqa: E402
from multinet.exporters import mcap as mcap_export  # noqa: E402
from multinet.exporters.lerobot import CODECS, export_lerobot  # noqa: E402
from viewer.rerun_view import export_rrd  # noqa: E402


def timed(fn) -> float:  # noqa: ANN001 - a thunk
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _size(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--models", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep the outputs in")
    args = ap.parse_args()
    folder, run_path, preds = bench_inputs(args.frames, args.models, args.keep,
                                           "export_formats_bench_")
    tub = folder / "bench_tub"
    shutil.rmtree(tub, ignore_errors=True)

    baseline = timed(lambda: read_frames(run_path))
    rrd = timed(lambda: export_rrd(run_path, folder / "bench.rrd", predictions=preds,
                                   overwrite=True))
    mcap = timed(lambda: mcap_export.export(ExportRequest(
        (run_path,), folder / "bench.mcap", predictions=preds)))
    donkey = timed(lambda: donkeycar_export.export(ExportRequest((run_path,), tub)))
    rows = [("rrd", rrd, (folder / "bench.rrd").stat().st_size / 1e6),
            ("mcap", mcap, (folder / "bench.mcap").stat().st_size / 1e6),
            ("donkeycar", donkey, _size(tub) / 1e6)]
    for codec in CODECS:
        ds = folder / f"bench_lerobot_{codec}"
        shutil.rmtree(ds, ignore_errors=True)
        secs = timed(lambda ds=ds, codec=codec: export_lerobot([run_path], ds, codec=codec))
        rows.append((f"lerobot {codec}", secs, _size(ds) / 1e6))
    print(f"frames {args.frames}, models {args.models}")
    print(f"baseline (read all frames)  {baseline:6.2f} s")
    for name, secs, mb in rows:
        print(f"{name:<12} {secs:6.2f} s  {mb:6.1f} MB   {secs / baseline:6.1f}x baseline, "
              f"{secs / rrd:5.2f}x rrd")


if __name__ == "__main__":
    main()
