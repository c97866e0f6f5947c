"""Live drive: control-loop rate and jitter, key-press-to-actuation latency, and autonomy before
and after one DAgger retraining from the live drive's corrections.

    python benchmarks/live_drive_bench.py [--workspace sample_data] [--model multinet-sample]
        [--seconds 8] [--presses 20] [--dagger] [--epochs 2] [--moments-per-epoch 640]

1. The loop alone (no server), the model driving on 2 cores: every-frame inference (the
   network in the loop) and latest-prediction inference (the network on its own thread), each
   against a baseline loop in the same process whose policy costs nothing (ConstantPolicy).
2. A real `multinet-view serve` (Rerun and viser on) with a WebSocket client as the steering
   tab: it presses the takeover `--presses` times; press -> actuation is the server's
   actuation time minus the client's send time (one machine, one monotonic clock), press ->
   seen is when the client gets the first correctional frame; plus the loop's rate and jitter
   with the tab connected.
3. `--dagger`: a drive of `--seconds` x 3 with the safety driver correcting, one retraining
   through POST /drive/retrain (the job queue), and the same drive (same world, seed and
   start) with the new model: autonomy % before and after.
The machine is shared: timings vary with the load, printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def load() -> str:
    return "load average " + " ".join(f"{v:.1f}" for v in os.getloadavg())


def loop_alone(policy, model: str | None, seconds: float, inference: str, out: Path) -> dict:  # noqa: ANN001
    from viewer.live_drive import LiveConfig, LiveSession

    config = LiveConfig(model=model or "const", start_s=20.0, inference=inference,
                        max_seconds=seconds)
    s = LiveSession(config, policy, out, name=out.stem)
    s.start()
    s.wait(seconds + 60)
    return s.stats.summary()


def part_loop(workspace: Path, model: str, seconds: float) -> None:
    from multinet.checkpoints import list_models
    from multinet.closed_loop import model_policy
    from multinet.sim import ConstantPolicy

    info = {m.name: m for m in list_models(workspace / "models")}[model]
    with tempfile.TemporaryDirectory() as tmp:
        rows = [("baseline (no network)", loop_alone(ConstantPolicy(0.5, 0.6), None, seconds,
                                                      "every-frame", Path(tmp) / "a.h5"))]
        for inference in ("every-frame", "latest"):
            stats = loop_alone(model_policy(info, "cpu"), model, seconds, inference,
                               Path(tmp) / f"{inference}.h5")
            rows.append((f"{model}, {inference}", stats))
    base = rows[0][1]["period_ms"]["std"] or 1e-9
    print(f"\n1. control loop alone, {seconds:g} s each ({load()})")
    print(f"{'policy':32s} {'Hz':>7s} {'period ms':>10s} {'jitter ms':>10s} {'p99 ms':>8s} "
          f"{'busy ms':>8s} {'overruns':>9s} {'age':>5s} {'jitter/base':>12s}")
    for name, s in rows:
        p = s["period_ms"]
        age = s["prediction_age_frames"]["mean"]
        print(f"{name:32s} {s['rate_hz']:7.2f} {p['mean']:10.2f} {p['std']:10.2f} "
              f"{p['p99']:8.2f} {s['busy_ms']['mean']:8.2f} {s['overruns']:9d} "
              f"{'-' if age is None else f'{age:.2f}':>5s} {p['std'] / base:12.2f}")


def start_server(workspace: Path) -> tuple[subprocess.Popen, str, Path]:
    log = workspace.parent / "serve.log"
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "viewer.cli", "serve", str(workspace),
                                 "--port", "0"], stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)
    deadline = time.monotonic() + 120
    import httpx

    while time.monotonic() < deadline:
        m = re.search(r"at (http://127\.0\.0\.1:\d+)/", log.read_text())
        if m:
            try:
                if httpx.get(f"{m.group(1)}/api/v1/health", timeout=2).status_code == 200:
                    return proc, m.group(1), log
            except httpx.TransportError:
                pass
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    raise RuntimeError(f"the server did not start: {log.read_text()[-1000:]}")


def stop_server(proc: subprocess.Popen) -> None:
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)


def wait_ended(api, timeout: float = 120) -> dict:  # noqa: ANN001
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = api.get("/drive").json()
        if s["state"] == "ended" and s["run_name"]:
            return s
        time.sleep(0.2)
    raise RuntimeError("the drive did not end")


def part_latency(url: str, api, model: str, presses: int) -> None:  # noqa: ANN001
    from websockets.sync.client import connect

    token = api.post("/drive", json={"model": model, "start_s": 20.0, "max_seconds": 300}).json()[
        "token"]
    actuation, seen, seq = [], [], 0
    with connect(url.replace("http", "ws") + f"/api/v1/drive/ws?token={token}") as ws:
        json.loads(ws.recv())

        def ticks(until: float):  # noqa: ANN202
            while time.monotonic() < until:
                try:
                    m = ws.recv(timeout=0.05)
                except TimeoutError:
                    continue
                if isinstance(m, str) and (d := json.loads(m))["type"] == "tick":
                    yield d

        def send(takeover: bool) -> float:
            nonlocal seq
            seq += 1
            t = time.monotonic()
            ws.send(json.dumps({"type": "input", "seq": seq, "takeover": takeover,
                                "steer": 0.5, "motor": 0.6}))
            return t

        for _ in ticks(time.monotonic() + 2.0):
            send(False)
        for _ in range(presses):
            t0, pressed = send(True), seq
            for d in ticks(t0 + 2.0):
                if d["operation"] == "correctional" and d["input_seq"] >= pressed:
                    actuation.append(d["actuated_at"] - t0)
                    seen.append(time.monotonic() - t0)
                    break
            hold = time.monotonic() + 0.3
            for _ in ticks(hold):
                send(True)
            send(False)
            for _ in ticks(time.monotonic() + 0.4):
                send(False)
        api.post("/drive/stop", json={"token": token})
    status = wait_ended(api)
    live = api.get(f"/runs/{status['run_name']}").json()["attrs"]["live"]
    a, s = np.array(actuation) * 1000, np.array(seen) * 1000
    print(f"\n2. through the server, a WebSocket client steering ({load()})")
    print(f"   press -> actuation: median {np.median(a):.1f} ms, p90 {np.quantile(a, 0.9):.1f}, "
          f"max {a.max():.1f} (n={len(a)} of {presses})")
    print(f"   press -> correctional frame at the client: median {np.median(s):.1f} ms, "
          f"p90 {np.quantile(s, 0.9):.1f}, max {s.max():.1f}")
    p = live["period_ms"]
    print(f"   loop with the tab connected: {live['rate_hz']:.2f} Hz, period {p['mean']:.2f} ms "
          f"+- {p['std']:.2f} (p99 {p['p99']:.2f}, max {p['max']:.2f}), busy "
          f"{live['busy_ms']['mean']:.2f} ms, overruns {live['overruns']}, prediction age "
          f"{live['prediction_age_frames']['mean']} frames, garbage collections "
          f"{live.get('gc_ms', {}).get('n')} (longest {live.get('gc_ms', {}).get('max')} ms)")


def drive_once(api, model: str, seconds: float) -> dict:  # noqa: ANN001
    r = api.post("/drive", json={"model": model, "start_s": 20.0, "seed": 3,
                                 "max_seconds": seconds})
    r.raise_for_status()
    return wait_ended(api, seconds + 120)


def part_dagger(api, model: str, seconds: float, epochs: int, moments: int | None) -> None:  # noqa: ANN001
    before = drive_once(api, model, seconds)
    body = {"model": model, "epochs": epochs, **({"moments_per_epoch": moments} if moments else {})}
    answer = api.post("/drive/retrain", json=body)
    answer.raise_for_status()
    answer = answer.json()
    t0 = time.monotonic()
    while (job := api.get(f"/jobs/{answer['job']['id']}").json())["state"] not in (
            "succeeded", "failed", "cancelled"):
        time.sleep(2)
    if job["state"] != "succeeded":
        raise RuntimeError(f"the retraining {job['state']}: {job.get('log_tail')}")
    trained = time.monotonic() - t0
    after = drive_once(api, answer["model"], seconds)
    print(f"\n3. DAgger from the live drive ({load()})")
    print(f"   {model}: autonomy {before['autonomy']:.1f} % over {before['seconds']:.1f} s, "
          f"{before['corrections']} corrections")
    print(f"   merged {answer['added_moments']} correction moments from "
          f"{len(answer['added_runs'])} live runs; retrained {answer['model']} "
          f"({epochs} epochs) in {trained:.0f} s")
    print(f"   {answer['model']}: autonomy {after['autonomy']:.1f} % over "
          f"{after['seconds']:.1f} s, {after['corrections']} corrections")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", type=Path, default=ROOT / "sample_data")
    ap.add_argument("--model", default="multinet-sample")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--presses", type=int, default=20)
    ap.add_argument("--dagger", action="store_true")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--moments-per-epoch", type=int, default=640)
    ap.add_argument("--skip-loop", action="store_true")
    args = ap.parse_args()
    import httpx

    if not args.skip_loop:
        part_loop(args.workspace, args.model, args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        ws = Path(tmp) / "workspace"
        shutil.copytree(args.workspace, ws, ignore=shutil.ignore_patterns("live", "jobs"))
        proc, url, _ = start_server(ws)
        try:
            with httpx.Client(base_url=f"{url}/api/v1", timeout=60) as api:
                part_latency(url, api, args.model, args.presses)
                if args.dagger:
                    part_dagger(api, args.model, 3 * args.seconds, args.epochs,
                                args.moments_per_epoch)
        finally:
            stop_server(proc)


if __name__ == "__main__":
    main()
