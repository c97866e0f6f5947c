"""Live drives: start, stop and switch the mode over REST; steer and watch over a WebSocket.

`POST /drive` starts a drive and returns a token; the page opens `WS /drive/ws?token=...` and
becomes the one tab that steers (`{"type": "input", "takeover": true, "steer": .., "motor": ..,
"seq": n}`), switches modes and stops. Any other tab gets a watch-only socket: its control
messages are answered `{"type": "error", "status": 409, ...}`. Frames stream as a JSON `tick`
followed by the left camera's JPEG (binary), newest first: a slow tab misses frames, the
drive never waits. The steering tab closing, or sending nothing for `SILENCE_S`, ends the drive,
and its run is written; so does nobody steering or watching for the drive's `unattended_s`
(`viewer.live_sessions`). Bodies are in `viewer.schemas`, the sessions in `Services.drives`.
See docs/LIVE_DRIVE.md.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any
from urllib.parse import urlsplit

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect

from viewer.deps import DrivesDep
from viewer.job_args import JobParamsError
from viewer.live import ModelNotFound
from viewer.live_drive import LiveConfig, LiveDriveError
from viewer.live_sessions import Controller, DriveConflict, LiveSessions, NoDrive
from viewer.schemas import DriveModeIn, DriveRetrainIn, DriveStartIn, DriveStopIn

SEND_HZ = 30.0  # the most frames a tab gets per second
SILENCE_S = 3.0  # the steering tab sends input at least every 0.25 s; this long silent ends it


router = APIRouter(prefix="/drive", tags=["drive"])


def _errors(e: Exception) -> HTTPException:
    if isinstance(e, ModelNotFound | NoDrive):
        return HTTPException(404, str(e).strip("'\""))
    if isinstance(e, DriveConflict):
        return HTTPException(409, str(e))
    return HTTPException(422, str(e))


HANDLED = (ModelNotFound, NoDrive, DriveConflict, LiveDriveError, JobParamsError, ValueError)
RESPONSES: dict[int | str, dict[str, Any]] = {
    404: {"description": "no such model, or no drive yet"},
    409: {"description": "a drive is running already / has ended / another tab steers"},
}


def _check_token(drives: LiveSessions, token: str) -> None:
    import secrets

    if drives.token is None or not secrets.compare_digest(token.encode(), drives.token.encode()):
        raise HTTPException(403, "this tab does not steer the drive (wrong token); only the "
                                 "tab that started it may stop it or switch its mode")


@router.get("")
def read_drive(drives: DrivesDep) -> dict[str, Any]:
    """The drive: state, pilot, modes, autonomy %, corrections, loop rate, view URLs."""
    return drives.status()


@router.post("", status_code=201, responses=RESPONSES)
async def create_drive(body: DriveStartIn, drives: DrivesDep) -> dict[str, Any]:
    """Start a live drive; the answer's `token` lets one WebSocket steer it."""
    try:
        config = LiveConfig(model=body.model, mode=body.mode, world_seed=body.world_seed,
                            condition=body.condition, seed=body.seed, start_s=body.start_s,
                            safety=body.safety, max_seconds=body.max_seconds,
                            unattended_s=body.unattended_s, second_model=body.second_model,
                            cue_threshold=body.cue_threshold, cue_window_s=body.cue_window_s)
        from multinet.sim import Condition

        Condition.parse(body.condition)
        _, token = await asyncio.to_thread(drives.start, config)
    except HANDLED as e:
        raise _errors(e) from None
    return {**drives.status(), "token": token}


@router.post("/stop", responses=RESPONSES)
async def stop_drive(body: DriveStopIn, drives: DrivesDep) -> dict[str, Any]:
    """End the drive and write its run; the answer names the run (`run_name`)."""
    _check_token(drives, body.token)
    try:
        await asyncio.to_thread(drives.stop, "stopped from the page")
    except HANDLED as e:
        raise _errors(e) from None
    return drives.status()


@router.post("/mode", responses=RESPONSES)
def update_drive_mode(body: DriveModeIn, drives: DrivesDep) -> dict[str, Any]:
    """Switch the behavioral mode while driving (applied at the next frame)."""
    _check_token(drives, body.token)
    try:
        drives.running().set_mode(body.mode)
    except HANDLED as e:
        raise _errors(e) from None
    return drives.status()


@router.get("/corrections")
async def read_corrections(drives: DrivesDep) -> dict[str, Any]:
    """What a retraining would merge: live runs with corrections, their training moments,
    and the model that drove the newest of them (read from the run files)."""
    return await asyncio.to_thread(drives.corrections)


@router.post("/retrain", status_code=201, responses=RESPONSES)
def create_retraining(body: DriveRetrainIn, drives: DrivesDep) -> dict[str, Any]:
    """DAgger: the live drives' corrections join the training set; a `train` job starts,
    fine-tuning the model that drove unless `fine_tune` is false."""
    try:
        return drives.retrain(body.model, epochs=body.epochs, fine_tune=body.fine_tune,
                              moments_per_epoch=body.moments_per_epoch, name=body.name)
    except HANDLED as e:
        raise _errors(e) from None


# ------------------------------------------------------------------------------- WebSocket


def _same_origin(ws: WebSocket) -> bool:
    """Browsers send Origin on WebSockets (not covered by CORS): only our own page may connect."""
    origin = ws.headers.get("origin")
    if origin is None:
        return True  # not a browser (a script on this machine)
    return urlsplit(origin).netloc == ws.headers.get("host", "")


@router.websocket("/ws")
async def drive_socket(ws: WebSocket, token: str | None = None) -> None:
    """Telemetry to every tab; input, mode and stop from the one tab that steers."""
    if not _same_origin(ws):
        await ws.close(code=1008, reason="cross-origin WebSocket refused")
        return
    drives: LiveSessions = ws.app.state.services.drives
    await ws.accept()
    drives.attach()  # someone is there: an unattended drive ends (LiveSessions._watch)
    try:
        await _serve_socket(ws, drives, token)
    finally:
        drives.detach()


async def _serve_socket(ws: WebSocket, drives: LiveSessions, token: str | None) -> None:
    controller, why = drives.claim(token)
    await ws.send_json({"type": "hello", "role": "controller" if controller else "viewer",
                        "reason": why or None, "status": drives.status()})
    sender = asyncio.create_task(_send_frames(ws, drives))
    reason = "the steering tab closed"
    try:
        await _receive(ws, drives, controller)
    except WebSocketDisconnect:
        pass
    except TimeoutError:
        reason = f"no input from the steering tab for {SILENCE_S:g} s (connection lost?)"
    finally:
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await sender
        if controller is not None:
            await asyncio.to_thread(drives.release, controller, reason)
        with contextlib.suppress(Exception):
            await ws.close()


async def _receive(ws: WebSocket, drives: LiveSessions, controller: Controller | None) -> None:
    while True:
        timeout = SILENCE_S if controller is not None else None
        message = await asyncio.wait_for(ws.receive_json(), timeout)
        if not isinstance(message, dict):
            await ws.send_json({"type": "error", "status": 422, "detail": "send JSON objects"})
            continue
        if controller is None:
            if message.get("type") in ("input", "mode", "stop"):
                await ws.send_json({"type": "error", "status": 409, "detail":
                                    "read-only: another tab steers this drive"})
            continue
        await _control(ws, drives, message)


async def _control(ws: WebSocket, drives: LiveSessions, message: dict[str, Any]) -> None:
    kind = message.get("type")
    try:
        session = drives.running()
        if kind == "input":
            session.set_input(takeover=bool(message.get("takeover")),
                              steer=message.get("steer", 0.5), motor=message.get("motor", 0.5),
                              seq=int(message.get("seq", 0)))
        elif kind == "mode":
            session.set_mode(str(message.get("mode")))
        elif kind == "stop":
            await asyncio.to_thread(drives.stop, "stopped from the page")
        elif kind != "ping":
            raise LiveDriveError(f"unknown message type {kind!r}: input, mode, stop or ping")
    except HANDLED as e:
        err = _errors(e)
        await ws.send_json({"type": "error", "status": err.status_code, "detail": err.detail})


async def _send_frames(ws: WebSocket, drives: LiveSessions) -> None:
    """Each new frame as soon as the views have it (newest only); `ended` when the drive ends.

    The views' thread wakes this coroutine through the event loop (no polling), so a frame
    reaches the page within a millisecond or two of being published; at most SEND_HZ a second.
    """
    loop = asyncio.get_running_loop()
    fresh = asyncio.Event()
    wake = lambda: loop.call_soon_threadsafe(fresh.set)  # noqa: E731 - called from a thread
    shown, status_at, sent_at, views = -1, 0.0, 0.0, None
    try:
        while True:
            if drives.views is not views:
                if views is not None:
                    views.unlisten(wake)
                views = drives.views
                if views is not None:
                    views.listen(wake)
            fresh.clear()  # before reading: a frame published from here on wakes the wait
            web = views.web if views is not None else None
            if web is not None and web[0] != shown and loop.time() - sent_at >= 0.8 / SEND_HZ:
                shown, sent_at = web[0], loop.time()
                await ws.send_json(web[1])
                await ws.send_bytes(web[2])
            if loop.time() - status_at > 0.5:
                status_at = loop.time()
                await ws.send_json({"type": "status", **drives.status()})
            session = drives.session
            if session is not None and session.state == "ended":
                await asyncio.to_thread(session.wait, 30)
                await ws.send_json({"type": "ended", **drives.status()})
                return
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(fresh.wait(), 0.5)
    finally:
        if views is not None:
            views.unlisten(wake)
