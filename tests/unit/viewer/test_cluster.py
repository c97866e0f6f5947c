"""`--ray`: the same numbers as in-process, on a real local Ray (2 CPUs, 127.0.0.1, no dashboard).

One Ray per module (its start costs seconds); `viewer.cluster.Cluster` uses a Ray this process
already started, so each command below runs once in-process and once as Ray tasks. The same
Ray shows what a failure does: a worker killed mid-task (the task runs again, the results are
unchanged) and a job cancelled from the page (SIGTERM to the job's process group: its driver
cancels its tasks and exits, and nothing of it runs on after on the Ray, which outlives it).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import psutil
import pytest
import torch

from multinet.checkpoints import save_checkpoint
from multinet.nets import NetConfig, build_net
from tests.experiment_workspace import TINY_EXPERIMENT, experiment_numbers, make_tiny_workspace
from tests.health_runs import SAMPLE, copy_run, flicker_run
from tests.mode_blind import MODES, write_mode_blind
from tests.waiting import wait_until
from viewer.cli import main

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
             log_to_driver=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


def _stdout(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    capsys.readouterr()
    assert main(argv) == 0
    return capsys.readouterr().out


def test_health_on_ray_is_the_in_process_report(local_ray, tmp_path: Path, capsys) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    copy_run(SAMPLE / "sim-01-direct-day-expert.h5", runs / "clean.h5")
    flicker_run(runs / "planted.h5")
    (runs / "broken.h5").write_bytes(b"no run")
    here = json.loads(_stdout(["health", str(tmp_path), "--json"], capsys))
    there = json.loads(_stdout(["health", str(tmp_path), "--json", "--ray", "local"], capsys))
    assert there == here
    assert [f["start"] for r in there["runs"] if r["run"] == "planted"
            for f in r["findings"]] == [400]
    assert [b["run"] for b in there["unreadable"]] == ["broken"]
    assert local_ray.is_initialized()  # a Ray the caller started is left running


def test_sensitivity_on_ray_writes_the_same_csv(local_ray, tmp_path: Path, make_run,
                                               capsys) -> None:
    root = tmp_path / "ws"
    for sub in ("runs", "models"):
        (root / sub).mkdir(parents=True)
    make_run(n=14, folder=root / "runs", name="a.h5", encoding="jpeg")
    make_run(n=10, folder=root / "runs", name="b.h5", behavioral=np.array([1] * 10))
    torch.manual_seed(0)
    save_checkpoint(root / "models" / "mn.safetensors", build_net(NetConfig()),
                    {"kind": "multinet", "modes": MODES, "epoch": 1})
    here, there = tmp_path / "here.csv", tmp_path / "there.csv"
    _stdout(["sensitivity", str(root), "--model", "mn", "--out", str(here)], capsys)
    main(["sensitivity", str(root), "--model", "mn", "--out", str(there), "--ray", "local"])
    assert "ray sensitivity mn" in capsys.readouterr().err  # the bar the job card reads
    assert there.read_text() == here.read_text()
    assert [line.split(",")[0] for line in there.read_text().splitlines()] == [
        "run", "a", "b", "all"]


def _drives(name: str, root: Path) -> dict:
    doc = json.loads((root / "results" / name / "autonomy.json").read_text())
    same = [{k: v for k, v in d.items() if k not in ("wall_s", "path", "run")}
            for d in doc["drives"]]
    return {"summary": doc["summary"], "drives": same, "routes": doc["routes"]}


def _drive_argv(root: Path, route_set: str = "smoke") -> list[str]:
    return ["evaluate", str(root), "--drive", "--route-set", route_set, "--modes",
            "direct,follow", "--references", "constant", "--models", "blind"]


@pytest.fixture(scope="module")
def drive_ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A workspace with a model the workers load from its file, and its drives in-process
    (results/here): the baseline of the Ray runs below."""
    root = tmp_path_factory.mktemp("drives")
    (root / "runs").mkdir()
    write_mode_blind(root / "models", "blind")
    assert main([*_drive_argv(root), "--name", "here"]) == 0
    return root


def test_drives_on_ray_are_the_in_process_drives(local_ray, drive_ws: Path, capsys) -> None:
    _stdout([*_drive_argv(drive_ws), "--name", "there", "--ray", "local"], capsys)
    here, there = _drives("here", drive_ws), _drives("there", drive_ws)
    assert there == here
    assert {(d["model"], d["mode"]) for d in there["drives"]} == {
        (m, mode) for m in ("constant", "blind") for mode in ("direct", "follow")}
    assert len(list((drive_ws / "runs" / "drives" / "there").glob("*.h5"))) == 8


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_experiment_on_ray_gives_the_in_process_numbers(local_ray, tmp_path: Path,
                                                        capsys) -> None:
    """The (trial, kind) trainings as Ray tasks: every trial's validation loss per mode and
    epoch, its training loss and ΔLoss% as in-process, to the bit."""
    ws = make_tiny_workspace(tmp_path / "ws")
    argv = ["experiment", str(ws), *TINY_EXPERIMENT]
    _stdout([*argv, "--name", "here"], capsys)
    _stdout([*argv, "--name", "there", "--ray", "local"], capsys)
    here, there = experiment_numbers(ws, "here"), experiment_numbers(ws, "there")
    assert there == here
    trials = there["trials"]
    assert sorted((t["kind"], t["seed"]) for t in trials.values()) == [
        ("mtl", 0), ("mtl", 1), ("multinet", 0), ("multinet", 1)]
    # the seeds matter, so the equality above is the same seeds giving the same numbers
    assert trials["0-multinet"]["curves"] != trials["1-multinet"]["curves"]
    assert set(there["delta"]["mtl"]) == {"direct", "follow", "furtive", "overall"}


def _title(proc: psutil.Process) -> str:
    """A process's title: a Ray worker's is `ray::<function>` while it runs a task of ours
    (`ray::IDLE` between tasks)."""
    try:
        return " ".join(proc.cmdline())
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return ""


def _workers(fn: str) -> list[psutil.Process]:
    """This test's Ray workers busy with `fn`: descendants of this process (the module's Ray
    is its child) titled `ray::fn`, so a Ray of another test module is never looked at."""
    return [c for c in psutil.Process().children(recursive=True)
            if _title(c).startswith(f"ray::{fn}")]


def _kill_a_worker_mid_drive(folder: Path, stop: threading.Event, killed: list) -> None:
    """kill -9 the first `ray::drive_task` worker seen writing its drive, and keep it in
    `killed` once it is dead with its run file still unpublished (the partial file is the
    writer's, `.NAME.PID.UUID.partial`): then the task was surely cut off mid-drive. A drive
    that published in between the look and the kill does not count; the next one is tried."""
    while not stop.is_set() and not killed:
        for partial in folder.glob(".*.partial") if folder.is_dir() else ():
            pid = int(partial.name.rsplit(".", 3)[1])
            worker = next((w for w in _workers("drive_task") if w.pid == pid), None)
            if worker is None:
                continue
            worker.kill()
            worker.wait(timeout=60)
            if partial.exists():
                killed.append((pid, partial))
                return
        stop.wait(0.01)  # a poll of the folder, not a wait for something to happen


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_task_whose_worker_is_killed_runs_again(local_ray, drive_ws: Path, capsys) -> None:
    drives = drive_ws / "runs" / "drives" / "killed"
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_a_worker_mid_drive, args=(drives, stop, killed))
    killer.start()
    try:
        code = main([*_drive_argv(drive_ws), "--name", "killed", "--ray", "local"])
    finally:
        stop.set()
        killer.join(timeout=120)
    assert killed, "no drive_task worker was caught writing its drive"
    (pid, partial), = killed
    assert partial.exists()  # it died mid-drive, before its writer published the run
    assert code == 0, capsys.readouterr().err
    assert _drives("killed", drive_ws) == _drives("here", drive_ws)
    assert len(list(drives.glob("*.h5"))) == 8  # the killed drive's file too, from its retry


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_cancelled_job_leaves_no_task_running(local_ray, tmp_path: Path) -> None:
    """The job worker as the server starts it (its own session, so SIGTERM to its group is
    the cancel, viewer.jobs), driving on a Ray this test started, which outlives it."""
    (tmp_path / "runs").mkdir()
    write_mode_blind(tmp_path / "models", "blind")
    address = local_ray.get_runtime_context().gcs_address
    argv = [*_drive_argv(tmp_path, "short"), "--name", "cancelled", "--ray", address]
    total = 2 * 2 * 4  # 2 drivers x 2 modes x 4 routes: more than the 2 CPUs run at once
    with open(tmp_path / "log.txt", "ab") as log:
        job = subprocess.Popen(
            [sys.executable, "-m", "viewer.job_worker", "--events", str(tmp_path / "ev.jsonl"),
             "--", *argv], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_until(lambda: _workers("drive_task"), 300, "no drive_task ever ran")
        os.killpg(job.pid, signal.SIGTERM)  # what jobs.JobManager.cancel sends first
        code = job.wait(timeout=120)
        wait_until(lambda: not _workers("drive_task"), 120,
                   "a drive_task still runs after its job was cancelled")
    finally:
        if job.poll() is None:
            os.killpg(job.pid, signal.SIGKILL)
            job.wait(timeout=60)
    log = (tmp_path / "log.txt").read_text()
    assert code == 128 + signal.SIGTERM, log[-2000:]  # the driver's own handler ended it
    assert re.search(r"^cancelled \(signal 15\): \d+ Ray tasks$", log, re.M), log[-2000:]
    done = list((tmp_path / "runs" / "drives" / "cancelled").glob("*.h5"))
    assert len(done) < total  # the pending drives never ran
    wait_until(lambda: local_ray.available_resources().get("CPU") == 2, 120,
               "the cancelled job's tasks still hold Ray's CPUs")  # Ray's own view of it


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)


def test_without_ray_installed_the_flag_names_the_extra(tmp_path: Path) -> None:
    (tmp_path / "runs").mkdir()
    p = _python("import sys; sys.modules['ray'] = None\n"  # as if Ray were not installed
                "from viewer.cli import main\n"
                f"sys.exit(main(['health', {str(tmp_path)!r}, '--ray', 'local']))")
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == ("multinet-view health: --ray needs Ray: "
                                "pip install 'multinet-view[cluster]'")


def test_without_the_flag_ray_is_never_imported(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    copy_run(SAMPLE / "sim-01-direct-day-expert.h5", runs / "clean.h5")
    p = _python("import sys\nfrom viewer.cli import main\n"
                f"code = main(['health', {str(tmp_path)!r}])\n"
                "assert 'ray' not in sys.modules, 'ray was imported'\nsys.exit(code)")
    assert p.returncode == 0, p.stderr


def test_a_job_reports_each_finished_task(tmp_path: Path) -> None:
    """As a server job (viewer.job_worker), the tasks' bar becomes the job card's progress."""
    pytest.importorskip("ray")
    runs = tmp_path / "runs"
    runs.mkdir()
    for i in range(3):
        copy_run(SAMPLE / "sim-01-direct-day-expert.h5", runs / f"r{i}.h5")
    events = tmp_path / "events.jsonl"
    p = subprocess.run([sys.executable, "-m", "viewer.job_worker", "--events", str(events), "--",
                        "health", str(tmp_path), "--ray", "local"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    lines = [json.loads(line) for line in events.read_text().splitlines()]
    messages = [e.get("message", "") for e in lines]
    assert "ray health histograms 3/3" in messages and "ray health reports 3/3" in messages
    assert [e for e in lines if "progress" in e][-1]["progress"] == 1.0  # (then the files written)


def test_a_job_may_start_a_local_ray_but_never_join_another(tmp_path: Path) -> None:
    from viewer.job_args import JobParamsError, build_argv
    from viewer.workspace import Workspace

    (tmp_path / "runs").mkdir()
    ws = Workspace.open(tmp_path, create=False)
    argv = build_argv("experiment", {"preset": "smoke", "ray": "local"}, ws)
    assert argv[argv.index("--ray") + 1] == "local"
    for address in ("auto", "10.0.0.5:6379", "ray://evil.example:10001"):
        with pytest.raises(JobParamsError, match="join a cluster from the command line"):
            build_argv("evaluate", {"drive": True, "ray": address}, ws)


def test_ray_without_drive_is_one_line(tmp_path: Path, capsys) -> None:
    (tmp_path / "runs").mkdir()
    assert main(["evaluate", str(tmp_path), "--ray", "local"]) == 2
    err = capsys.readouterr().err.strip()
    assert "give it with --drive" in err and "\n" not in err
