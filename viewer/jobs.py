"""Jobs: long commands (sample, train, experiment, evaluate, export) in child processes.

Each job is `python -m viewer.job_worker` in its own process group, with its log and progress
events in `WORKSPACE/jobs/<id>/`. A monitor thread reads the events, notices exits and starts
queued jobs: one training-type job at a time by default (a 2-core machine trains one model well,
two badly), exports beside it. The server never waits on a job, so a job that crashes or is
killed only becomes `failed`, with its log tail; cancel terminates the whole process group.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from viewer.job_args import build_argv
from viewer.job_worker import SERVER_PID_ENV
from viewer.workspace import Workspace

TRAINING_KINDS = ("sample", "train", "experiment", "evaluate", "dagger")  # CPU-heavy: one at a time
FINAL = ("succeeded", "failed", "cancelled")
TICK_S = 0.1
KILL_AFTER_S = 5.0  # SIGTERM, then SIGKILL if the group is still there
LOG_TAIL_LINES = 30
MAX_QUEUED = 32  # jobs waiting to start; beyond, submit refuses (HTTP 429), the queue stays short
OUTPUT_FOLDERS = ("runs", "models", "results", "recordings")
log = logging.getLogger("multinet_view.jobs")


class JobNotFound(KeyError):
    def __str__(self) -> str:
        return f"no job with id {self.args[0]!r}"


class JobFinished(Exception):
    """A job that has already finished cannot be cancelled."""


class QueueFullError(Exception):
    """The queue holds its limit of waiting jobs; the message says how many and what to do."""


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


@dataclass
class Job:
    id: str
    kind: str
    params: dict[str, Any]
    argv: list[str]
    created: str
    state: str = "queued"
    progress: float = 0.0
    message: str = "queued"
    started: str | None = None
    finished: str | None = None
    exit_code: int | None = None
    result: dict[str, Any] | None = None
    log_tail: str | None = None
    revision: int = 0
    pid: int | None = None
    proc: subprocess.Popen | None = field(default=None, repr=False)
    cancel_at: float | None = field(default=None, repr=False)
    events_offset: int = field(default=0, repr=False)
    before: set[str] = field(default_factory=set, repr=False)
    written: set[str] = field(default_factory=set, repr=False)  # what its worker wrote, absolute

    def public(self) -> dict[str, Any]:
        keys = (
            "id",
            "kind",
            "state",
            "progress",
            "message",
            "params",
            "created",
            "started",
            "finished",
            "exit_code",
            "pid",
            "result",
            "log_tail",
        )
        return {k: getattr(self, k) for k in keys}

    def record(self) -> dict[str, Any]:
        """What job.json keeps: everything but the live process and the monitor's bookkeeping."""
        skip = ("proc", "cancel_at", "events_offset", "before", "written")
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in skip}


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1, default=str)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class JobManager:
    """Submit, list, cancel jobs; a monitor thread runs the queue."""

    def __init__(
        self,
        workspace: Workspace,
        *,
        max_training: int = 1,
        max_export: int = 2,
        max_queued: int = MAX_QUEUED,
    ) -> None:
        self.workspace = workspace
        self.max_training, self.max_export = max_training, max_export
        self.max_queued = max_queued
        self._jobs: dict[str, Job] = {}
        self._lock = threading.Lock()
        self.changed = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- life cycle -------------------------------------------------------------------------

    def start(self) -> None:
        self._load_history()
        self._thread = threading.Thread(target=self._monitor, name="jobs", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the monitor and every running job (the server is going away)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        with self._lock:
            running = [j for j in self._jobs.values() if j.proc is not None]
        for job in running:
            _signal_group(job, signal.SIGTERM)
        deadline = time.monotonic() + KILL_AFTER_S
        for job in running:
            try:
                job.proc.wait(timeout=max(deadline - time.monotonic(), 0.1))  # type: ignore[union-attr]
            except subprocess.TimeoutExpired:
                _signal_group(job, signal.SIGKILL)
                job.proc.wait()  # type: ignore[union-attr]
            with self._lock:
                self._finish(job, cancelled=True, message="the server stopped")

    def _load_history(self) -> None:
        """Jobs of earlier servers, so the page can still show them (and their logs)."""
        for path in sorted(self.workspace.jobs.glob("*/job.json")):
            try:
                data = json.loads(path.read_text())
                job = Job(**{k: v for k, v in data.items() if k in Job.__dataclass_fields__})
            except (OSError, ValueError, TypeError):
                continue
            if job.state not in FINAL:
                job.state, job.message = "failed", self._reconcile(job)
                job.finished = job.finished or _now()
                job.log_tail = _tail(self._folder(job) / "log.txt")
                self._save(job)
            self._jobs[job.id] = job

    def _reconcile(self, job: Job) -> str:
        """Why a job an earlier server left unfinished failed, after ending its worker if it
        still runs (it would go on writing beside the new server's jobs, outside the limit of
        trainings). Its half-written files are `.tmp`/`.partial` names, never listed, and
        `serve` clears them (Workspace.remove_leftovers)."""
        if job.state == "queued" or job.pid is None:
            return "the server stopped while this job was queued; submit it again"
        if _is_worker(job.pid, self._folder(job)):
            _signal_group(job, signal.SIGKILL)
            _wait_gone(job.pid)
            return (f"the server stopped while this job was running; its worker (pid {job.pid})"
                    " still ran and was stopped when the server started again")
        return ("the server stopped while this job was running; its worker is gone "
                "(it ended with the server)")

    # ---- the public API ---------------------------------------------------------------------

    def submit(self, kind: str, params: dict[str, Any]) -> Job:
        """Queue a job; raises JobParamsError (a ValueError) or QueueFullError before it starts."""
        argv = build_argv(kind, params, self.workspace)
        job = Job(uuid.uuid4().hex[:12], kind, dict(params), argv, _now())
        with self._lock:
            waiting = sum(j.state == "queued" for j in self._jobs.values())
            if waiting >= self.max_queued:
                raise QueueFullError(
                    f"{waiting} jobs are waiting already (the limit is {self.max_queued}); "
                    "let some finish or cancel some, then submit again"
                )
            self._folder(job).mkdir(parents=True)
            self._jobs[job.id] = job
            self._save(job)
            self._touch(job)
        return job

    def list(self) -> list[Job]:
        with self._lock:
            return sorted(self._jobs.values(), key=lambda j: j.created, reverse=True)

    def get(self, job_id: str) -> Job:
        with self._lock:
            job = self._jobs.get(job_id)
        if job is None:
            raise JobNotFound(job_id)
        return job

    def cancel(self, job_id: str) -> Job:
        job = self.get(job_id)
        with self._lock:
            if job.state in FINAL:
                raise JobFinished(f"job {job_id} already {job.state}")
            if job.proc is None:
                self._finish(job, cancelled=True, message="cancelled before it started")
                return job
            job.message, job.cancel_at = "cancelling", time.monotonic()
            self._touch(job)
        _signal_group(job, signal.SIGTERM)
        return job

    def log(self, job_id: str, max_bytes: int = 2 << 20) -> str:
        path = self._folder(self.get(job_id)) / "log.txt"
        if not path.exists():
            return ""
        with open(path, "rb") as fh:
            fh.seek(max(path.stat().st_size - max_bytes, 0))
            return fh.read().decode(errors="replace")

    def running_count(self) -> int:
        with self._lock:
            return sum(j.state == "running" for j in self._jobs.values())

    # ---- the monitor ------------------------------------------------------------------------

    def _monitor(self) -> None:
        while not self._stop.wait(TICK_S):
            try:
                with self._lock:
                    for job in list(self._jobs.values()):
                        if job.proc is not None:
                            self._poll(job)
                    self._schedule()
            except Exception:  # noqa: BLE001 - the queue must outlive any one bad job
                log.exception("the job monitor hit an error; it goes on")

    def _schedule(self) -> None:
        running = [j for j in self._jobs.values() if j.state == "running"]
        queued = sorted(
            (j for j in self._jobs.values() if j.state == "queued"), key=lambda j: j.created
        )
        for job in queued:
            training = job.kind in TRAINING_KINDS
            busy = sum((j.kind in TRAINING_KINDS) == training for j in running)
            if busy < (self.max_training if training else self.max_export):
                self._launch(job)
                running.append(job)

    def _launch(self, job: Job) -> None:
        folder = self._folder(job)
        job.before = _outputs(self.workspace)
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{SERVER_PID_ENV: str(os.getpid())})
        cmd = [
            sys.executable,
            "-m",
            "viewer.job_worker",
            "--events",
            str(folder / "events.jsonl"),
            "--",
            job.kind,
            *job.argv,
        ]
        with open(folder / "log.txt", "ab") as log:
            try:
                job.proc = subprocess.Popen(
                    cmd,
                    cwd=self.workspace.root,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL,
                    env=env,
                    start_new_session=True,
                )
            except (OSError, ValueError) as e:  # ValueError: an argument no process can take
                self._finish(job, failed=True, message=f"could not start: {e}")
                return
        job.pid, job.state, job.started, job.message = job.proc.pid, "running", _now(), "running"
        self._save(job)
        self._touch(job)

    def _poll(self, job: Job) -> None:
        self._read_events(job)
        code = job.proc.poll()  # type: ignore[union-attr]
        if code is None:
            if job.cancel_at is not None and time.monotonic() - job.cancel_at > KILL_AFTER_S:
                _signal_group(job, signal.SIGKILL)
            return
        self._read_events(job)
        job.exit_code = code
        if job.cancel_at is not None:
            self._finish(job, cancelled=True, message="cancelled")
        elif code == 0:
            self._finish(job, message="done")
        else:
            how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
            self._finish(job, failed=True, message=f"failed ({how})")

    def _read_events(self, job: Job) -> None:
        path = self._folder(job) / "events.jsonl"
        try:
            with open(path, "rb") as fh:
                fh.seek(job.events_offset)
                chunk = fh.read()
        except FileNotFoundError:
            return
        end = chunk.rfind(b"\n") + 1  # only whole lines; a half-written one waits for the next tick
        if end == 0:
            return
        job.events_offset += end
        for line in chunk[:end].splitlines():
            try:
                event = json.loads(line)
            except ValueError:
                continue
            if "progress" in event:
                job.progress = float(event["progress"])
            if "message" in event and job.cancel_at is None:
                job.message = str(event["message"])[:500]
            if isinstance(event.get("result"), dict):
                job.result = {**(job.result or {}), **event["result"]}
            if isinstance(event.get("written"), list):
                job.written.update(str(p) for p in event["written"])
        self._touch(job)

    def _finish(
        self, job: Job, *, failed: bool = False, cancelled: bool = False, message: str
    ) -> None:
        if job.state in FINAL:
            return
        job.state = "cancelled" if cancelled else "failed" if failed else "succeeded"
        job.message, job.finished, job.proc = message, _now(), None
        if job.state == "succeeded":
            job.progress = 1.0
            new = (_outputs(self.workspace) - job.before) & _relative(self.workspace, job.written)
            job.result = {**(job.result or {}), "files": sorted(new)}
        else:
            job.log_tail = _tail(self._folder(job) / "log.txt")
        self._save(job)
        self._touch(job)

    # ---- helpers ----------------------------------------------------------------------------

    def _folder(self, job: Job) -> Path:
        return self.workspace.jobs / job.id

    def _save(self, job: Job) -> None:
        try:
            _write_json(self._folder(job) / "job.json", job.record())
        except OSError:
            pass  # history is a convenience; a full disk must not stop the queue

    def _touch(self, job: Job) -> None:
        """Mark a change (the events stream waits on it); call with the lock held."""
        job.revision += 1
        self.changed.notify_all()


def _signal_group(job: Job, sig: int) -> None:
    if job.pid is None:
        return
    try:
        os.killpg(job.pid, sig)  # start_new_session made the child its group's leader
    except (ProcessLookupError, PermissionError):
        pass


def _is_worker(pid: int, folder: Path) -> bool:
    """True when `pid` is the job worker of the job in `folder` (not a process that reuses
    the id): its command line names the job's events file."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return b"viewer.job_worker" in cmdline and str(folder / "events.jsonl").encode() in cmdline


def _wait_gone(pid: int, timeout: float = KILL_AFTER_S) -> None:
    """Until the process is gone or a zombie (another process, long gone, is its parent)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            return
        if state == "Z":
            return
        time.sleep(0.05)


def _outputs(workspace: Workspace) -> set[str]:
    """Files in the output folders, relative to the workspace, to tell what a job made."""
    found: set[str] = set()
    for name in OUTPUT_FOLDERS:
        for p in (workspace.root / name).rglob("*"):
            if p.is_file() and not p.name.startswith("."):
                found.add(p.relative_to(workspace.root).as_posix())
    return found


def _relative(workspace: Workspace, written: set[str]) -> set[str]:
    """The files a worker wrote, as `_outputs` names them: only this job's files are its result
    (a diff of the folders alone would claim what another job wrote meanwhile)."""
    root = str(workspace.root)
    return {os.path.relpath(p, root).replace(os.sep, "/") for p in written
            if os.path.commonpath([root, p]) == root}


def _tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    try:
        with open(path, "rb") as fh:
            fh.seek(max(path.stat().st_size - 16384, 0))
            text = fh.read().decode(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.splitlines()[-lines:])
