"""`--ray`: the same numbers as in-process, on a real local Ray (2 CPUs, 127.0.0.1, no dashboard).

One Ray per module (its start costs seconds); `viewer.cluster.Cluster` uses a Ray this process
already started, so each command below runs once in-process and once as Ray tasks.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from multinet.checkpoints import save_checkpoint
from multinet.nets import NetConfig, build_net
from tests.health_runs import SAMPLE, copy_run, flicker_run
from tests.mode_blind import MODES, write_mode_blind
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


def test_drives_on_ray_are_the_in_process_drives(local_ray, tmp_path: Path, capsys) -> None:
    (tmp_path / "runs").mkdir()
    write_mode_blind(tmp_path / "models", "blind")  # a model the workers load from its file
    argv = ["evaluate", str(tmp_path), "--drive", "--route-set", "smoke", "--modes",
            "direct,follow", "--references", "constant", "--models", "blind"]
    _stdout([*argv, "--name", "here"], capsys)
    _stdout([*argv, "--name", "there", "--ray", "local"], capsys)
    here, there = _drives("here", tmp_path), _drives("there", tmp_path)
    assert there == here
    assert {(d["model"], d["mode"]) for d in there["drives"]} == {
        (m, mode) for m in ("constant", "blind") for mode in ("direct", "follow")}
    assert len(list((tmp_path / "runs" / "drives" / "there").glob("*.h5"))) == 8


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
