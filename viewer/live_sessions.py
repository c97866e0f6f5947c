"""The server's live drives: at most one at a time, and at most one browser tab steering it.

`LiveSessions` starts a `viewer.live_drive.LiveSession` with a workspace model (or the person
as the pilot), writes it to `runs/live/<time>-<model>-<mode>.h5` (run name `live--<stem>`),
attaches the views (`viewer.live_views`), and hands out the right to steer: the request that
starts a drive gets a token; the first WebSocket that presents it steers, any other tab only
watches. When the steering tab goes away the drive ends (and its run is written).

`retrain` is the DAgger step: the live runs whose corrections give training moments are part
of the workspace's runs, so a `train` job (through the server's job queue) trains the next
model on the recorded runs plus those corrections; a manifest under `results/live-dagger/`
says which runs and how many correction moments went in.
"""

from __future__ import annotations

import json
import logging
import os
import re
import secrets
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from multinet.modes import BEHAVIORAL_NAMES
from multinet.recovery import (
    Recovered,
    RecoveryError,
    partial_owner,
    process_alive,
    recover_partial,
)
from viewer.live_drive import PERSON, LiveConfig, LiveDriveError, LiveSession
from viewer.live_views import LiveViews

log = logging.getLogger("multinet_view.live_sessions")
LIVE_FOLDER = "live"  # under runs/: the live drives (run names live--<stem>)
MANIFESTS = "live-dagger"  # under results/: what each retraining was given


class DriveConflict(RuntimeError):
    """The request clashes with the drive's state (one running already, another tab steering)."""


class NoDrive(LookupError):
    """There is no live drive to act on; the message says how to start one."""


@dataclass
class Controller:
    id: str
    since: float


class LiveSessions:
    """One live drive per server, its views, and who steers it."""

    def __init__(self, services: Any) -> None:
        self.services = services  # viewer.services.Services
        self.session: LiveSession | None = None
        self.views: LiveViews | None = None
        self.recovered: list[Recovered] = []  # runs salvaged from killed drives at start
        self._token: str | None = None
        self._claimable = False
        self._controller: Controller | None = None
        self._sockets = 0  # drive WebSockets open (the steering tab and watchers)
        self._alone_since: float | None = time.monotonic()  # when the last socket left
        self._lock = threading.Lock()

    # ---- sessions --------------------------------------------------------------------------

    def start(self, config: LiveConfig, *, claimable: bool = False) -> tuple[LiveSession, str]:
        """Start a drive; returns it and the token that lets one tab steer it.

        `claimable`: the first tab that connects may steer without the token (a drive started
        from the command line, where no browser asked for it).
        """
        with self._lock:
            if self.session is not None and self.session.state != "ended":
                raise DriveConflict(f"a live drive ({self.session.name}) is running; stop it "
                                    "before starting another")
            policy, modes = self._policy(config)
            path = self._run_path(config)
            session = LiveSession(config, policy, path, name=path.stem, model_modes=modes)
            if self.views is not None:
                self.views.stop()
            self.views = LiveViews(session, services=self.services.views)
            self.session, self._token = session, secrets.token_urlsafe(16)
            self._claimable, self._controller = claimable, None
            if self._sockets == 0:
                self._alone_since = time.monotonic()
            session.start()
            self.views.start()
            threading.Thread(target=self._watch, args=(session,), name="live-drive watch",
                             daemon=True).start()
            return session, self._token

    def _watch(self, session: LiveSession) -> None:
        """End a drive nobody steers or watches for `unattended_s` (one started over REST
        whose page never connected would otherwise drive its whole `max_seconds` unseen)."""
        limit = session.config.unattended_s
        while not session.ended.wait(0.2):
            with self._lock:
                since = self._alone_since
            if since is not None and time.monotonic() - since >= limit:
                session.stop(f"nobody steered or watched it for {limit:g} s")
                return

    # ---- who is there -----------------------------------------------------------------------

    def attach(self) -> None:
        """A drive WebSocket opened (steering or watching)."""
        with self._lock:
            self._sockets += 1
            self._alone_since = None

    def detach(self) -> None:
        with self._lock:
            self._sockets = max(0, self._sockets - 1)
            if self._sockets == 0:
                self._alone_since = time.monotonic()

    def _policy(self, config: LiveConfig) -> tuple[Any, tuple[str, ...]]:
        if config.model is None:
            from multinet.sim import ConstantPolicy

            return ConstantPolicy(0.5, 0.5), BEHAVIORAL_NAMES  # never asked: the person drives
        from multinet.closed_loop import model_policy

        info = self.services.live.info(config.model)  # ModelNotFound: 404
        modes = tuple(info.modes)
        if config.mode not in modes:
            raise LiveDriveError(f"model {config.model!r} was not trained on mode "
                                 f"{config.mode!r}; it knows {', '.join(modes)}")
        device = _device(self.services.settings.device)
        try:
            policy = model_policy(info, device)
        except (ValueError, KeyError, RuntimeError, OSError) as e:
            raise LiveDriveError(f"model {config.model!r} cannot be loaded: {e}") from None
        if config.second_model is None:
            return policy, modes
        from multinet.takeover_cue import SecondOpinion

        second = self.services.live.info(config.second_model)  # ModelNotFound: 404
        if config.second_model == config.model:
            raise LiveDriveError("the second model must be another model than the one driving")
        try:
            return SecondOpinion(policy, model_policy(second, device)), modes
        except (ValueError, KeyError, RuntimeError, OSError) as e:
            raise LiveDriveError(f"model {config.second_model!r} cannot be loaded: {e}") from None

    def _run_path(self, config: LiveConfig) -> Path:
        folder = self.services.workspace.runs / LIVE_FOLDER
        folder.mkdir(parents=True, exist_ok=True)
        pilot = re.sub(r"[^A-Za-z0-9_.-]+", "_", config.model or PERSON)[:60]
        stem = f"{time.strftime('%Y%m%d-%H%M%S')}-{pilot}-{config.mode}"
        path, n = folder / f"{stem}.h5", 1
        while path.exists():
            n += 1
            path = folder / f"{stem}-{n}.h5"
        return path

    def current(self) -> LiveSession:
        if self.session is None:
            raise NoDrive("no live drive has been started; POST /api/v1/drive to start one")
        return self.session

    def running(self) -> LiveSession:
        s = self.current()
        if s.state == "ended":
            raise DriveConflict(f"the live drive {s.name} has ended ({s.reason}); start a new one")
        return s

    def stop(self, reason: str = "stopped") -> LiveSession:
        s = self.current()
        s.stop(reason)
        return s

    def recover(self) -> list[Recovered]:
        """Server start: the partial runs of drives whose server was killed become runs.

        A partial file whose writer still lives (another server on this workspace) is left
        alone; one with no whole frame is removed; one that cannot be read is kept, and said.
        """
        folder = self.services.workspace.runs / LIVE_FOLDER
        if not folder.is_dir():
            return []
        for partial in sorted(folder.glob(".*.partial")):
            pid = partial_owner(partial)
            if pid is None or (pid != os.getpid() and process_alive(pid)):
                continue
            try:
                done = recover_partial(partial, note={
                    "reason": "the server writing this live drive ended without closing it "
                              "(killed?)", "pid": pid})
            except RecoveryError as e:
                if "no whole frame" in str(e):
                    partial.unlink(missing_ok=True)
                log.warning("live drive %s not recovered: %s", partial.name, e)
                continue
            self.recovered.append(done)
            log.warning("recovered the live drive %s--%s: %d whole frames (of %d written) "
                        "from %s", LIVE_FOLDER, done.path.stem, done.frames, done.declared,
                        partial.name)
        return self.recovered

    def close(self) -> None:
        """Server shutdown: end the drive (its run is written) and the views."""
        if self.session is not None:
            self.session.stop("the server stopped")
        if self.views is not None:
            self.views.stop()

    def status(self) -> dict[str, Any]:
        if self.session is None:
            return {"state": "idle", "name": None, "controlled": False, "rerun_url": None,
                    "viser_url": self._viser_url(), "run_name": None}
        s = self.session.status()
        run = self.session.run_path
        s.update(controlled=self._controller is not None,
                 rerun_url=self.views.rerun_url if self.views else None,
                 viser_url=self._viser_url(),
                 views=dict(self.views.reasons) if self.views else {},
                 run_name=f"{LIVE_FOLDER}--{run.stem}" if run else None)
        return s

    def _viser_url(self) -> str | None:
        return getattr(self.services.views.viser, "url", None)

    # ---- who steers -------------------------------------------------------------------------

    def claim(self, token: str | None) -> tuple[Controller | None, str]:
        """The controller for this connection, or None (watch only) with the reason."""
        with self._lock:
            s = self.session
            if s is None or s.state == "ended":
                return None, "no live drive is running"
            allowed = (token is not None and secrets.compare_digest(token, self._token or "")) \
                or (self._claimable and self._controller is None)
            if not allowed:
                return None, "another tab started this drive and steers it"
            if self._controller is not None:
                return None, "another tab is steering this drive; close it to steer here"
            self._controller = Controller(secrets.token_hex(8), time.monotonic())
            self._claimable = False
            return self._controller, ""

    def release(self, controller: Controller, reason: str) -> None:
        """The steering tab went away: the drive ends, so nobody drives blind."""
        with self._lock:
            if self._controller is None or self._controller.id != controller.id:
                return
            self._controller = None
            s = self.session
        if s is not None and s.state != "ended":
            s.stop(reason)

    @property
    def token(self) -> str | None:
        return self._token

    # ---- DAgger -----------------------------------------------------------------------------

    def corrections(self) -> dict[str, Any]:
        """What DAgger would merge now: the live drives whose corrections give training
        moments, and the model that drove the newest of them (the page's default to retrain),
        read from the run files, so a fresh page after a restart knows it too."""
        added = self._correction_runs()
        newest = max(added, key=lambda p: p.stat().st_mtime, default=None)
        return {"runs": [f"{LIVE_FOLDER}--{p.stem}" for p in sorted(added)],
                "moments": int(sum(added.values())),
                "model": _driver(newest) if newest is not None else None}

    def _correction_runs(self) -> dict[Path, int]:
        from multinet.dagger import correction_moments
        from multinet.moments import MomentConfig
        from multinet.runs import list_runs

        folder = self.services.workspace.runs / LIVE_FOLDER
        if not folder.is_dir():
            return {}
        gives = {}
        for p in list_runs(folder):
            try:
                gives[p] = correction_moments(p, MomentConfig())
            except (OSError, ValueError, KeyError) as e:  # an unreadable run adds nothing
                log.warning("live run %s skipped for DAgger: %s", p.name, e)
        return {p: n for p, n in gives.items() if n > 0}

    def retrain(self, model: str, *, epochs: int, moments_per_epoch: int | None,
                name: str | None, fine_tune: bool = True) -> dict[str, Any]:
        """Merge the live corrections into the training set and start a `train` job.

        `fine_tune` (the default, as the paper's DAgger): the new model starts from the
        weights of `model`, the one that drove; otherwise it is trained fresh (same kind)."""
        from multinet.checkpoints import write_atomic
        from multinet.runs import list_runs

        ws = self.services.workspace
        info = self.services.live.info(model)  # ModelNotFound: 404
        added = self._correction_runs()
        if not added:
            raise LiveDriveError("no live drive has correction segments yet: drive, hold the "
                                 "takeover key where the model errs, then retrain")
        name = name or self._next_name(model)
        if name in {m.name for m in self.services.live.models()}:
            raise DriveConflict(f"a model named {name!r} exists; choose another name")
        params: dict[str, Any] = {"kind": info.kind, "name": name, "epochs": epochs,
                                  "fresh": True, "modes": ",".join(info.modes)}
        if fine_tune:
            params["fine_tune"] = model
        if moments_per_epoch:
            params["moments_per_epoch"] = moments_per_epoch
            params["batch_size"] = min(64, moments_per_epoch)  # the trainer's default batch: 64
        job = self.services.jobs.submit("train", params)  # JobParamsError: 422
        manifest = ws.results / MANIFESTS / f"{name}.json"
        doc = {"model": name, "base_model": model, "fine_tuned": fine_tune, "job": job.id,
               "runs": [str(p.relative_to(ws.root)) for p in list_runs(ws.runs)],
               "added": [str(p.relative_to(ws.root)) for p in added],
               "added_moments": int(sum(added.values())), "params": params,
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        write_atomic(manifest, json.dumps(doc, indent=1).encode())
        return {"job": job.public(), "model": name, "base_model": model,
                "fine_tuned": fine_tune, "added_runs": doc["added"],
                "added_moments": doc["added_moments"],
                "manifest": str(manifest.relative_to(ws.root))}

    def _next_name(self, model: str) -> str:
        base = re.sub(r"-live\d+$", "", model)
        taken = {m.name for m in self.services.live.models()}
        n = 1
        while f"{base}-live{n}" in taken:
            n += 1
        return f"{base}-live{n}"


def _driver(path: Path) -> str | None:
    """The model that drove a live run (its `drive` attribute is `live:<model>`), or None
    when the person drove or the file does not say."""
    from multinet.runs import Run

    try:
        with Run(path) as run:
            drive = str(run.attrs.get("drive", ""))
    except (OSError, ValueError, KeyError):
        return None
    model = drive.removeprefix("live:") if drive.startswith("live:") else None
    return None if model in (None, "", PERSON) else model


def _device(name: str) -> str:
    if name != "auto":
        return name
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


__all__ = ["LIVE_FOLDER", "Controller", "DriveConflict", "LiveSessions", "NoDrive"]
