"""Rerun: the embedded web viewer's files, the shown run and live drives, on the API's own port.

Nothing Rerun-related listens anywhere else, so these routes are the whole of what a page can
reach of Rerun, and each one answers only the API's own page: the Host must be a loopback name
(when the server binds loopback, as the app's TrustedHostMiddleware also says) and a request a
browser marks as coming from another origin (`Origin`, `Sec-Fetch-Site`) is refused with 403.
A page on another local port (browsers reach every 127.x port) or a DNS-rebinding page gets
nothing. Recordings stream as `.rrd` over HTTP: the web viewer decodes them as they arrive, and a
live drive's stream stays open, tailing its growing file, until the drive ends.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

import anyio
from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import FileResponse, StreamingResponse

from viewer.deps import SettingsDep, ViewsDep
from viewer.loopback import is_loopback, is_loopback_host_header
from viewer.rerun_view import LiveStream, RerunService
from viewer.rerun_web import VIEWER_FILES, cache_dir, rerun_version

SAME_ORIGIN_FETCH = ("same-origin", "none")  # Sec-Fetch-Site values of our own page
CHUNK = 1 << 20  # bytes a live stream reads at a time
TAIL_EVERY_S = 0.05  # how often a live stream looks for new bytes
NO_STORE = {"Cache-Control": "no-store"}
RRD_TYPE = "application/octet-stream"


def own_origin_only(request: Request, settings: SettingsDep) -> None:
    """403 unless the request comes from the API's own page (or no page at all, like curl).

    The page's origin is exactly `http://` + the Host it asked (the rule of the drive socket and
    of viser's guard), so neither another local port nor a rebound DNS name passes.
    """
    host = request.headers.get("host", "")
    if is_loopback(settings.host) and not is_loopback_host_header(host):
        raise HTTPException(403, "Rerun data is served to this machine's own page only")
    origin = request.headers.get("origin")
    if origin is not None and origin.lower() != f"http://{host}".lower():
        raise HTTPException(403, f"origin {origin[:100]!r} is not this server's page")
    site = request.headers.get("sec-fetch-site")
    if site is not None and site not in SAME_ORIGIN_FETCH:
        raise HTTPException(403, f"a {site[:40]} request is refused: Rerun data is this page's")


router = APIRouter(prefix="/rerun", tags=["rerun"], dependencies=[Depends(own_origin_only)])


def _service(views: ViewsDep) -> RerunService:
    service = views.rerun.service
    if not isinstance(service, RerunService):
        raise HTTPException(404, f"Rerun is not available: {views.rerun.reason or 'not started'}")
    return service


RerunDep = Annotated[RerunService, Depends(_service)]


@router.get("/viewer")
def read_viewer() -> dict[str, str]:
    """Where the web viewer's script and wasm are (their URLs carry the rerun version)."""
    version = rerun_version()
    base = f"/api/v1/rerun/viewer/{version}"
    return {"version": version, "script": f"{base}/re_viewer.js",
            "wasm": f"{base}/re_viewer_bg.wasm"}


@router.get("/viewer/{version}/{name}")
def read_viewer_file(version: str, name: str, _: RerunDep) -> FileResponse:
    """One of the web viewer's files, copied out of the rerun-sdk wheel (`viewer.rerun_web`)."""
    if version != rerun_version() or name not in VIEWER_FILES:
        raise HTTPException(404, f"no Rerun viewer file {version}/{name}")
    path = cache_dir() / name
    if not path.is_file():
        raise HTTPException(404, "the Rerun viewer files are not prepared yet")
    return FileResponse(path, media_type=VIEWER_FILES[name],
                        headers={"Cache-Control": "private, max-age=31536000, immutable"})


@router.get("/recordings/{generation}.rrd")
def read_recording(generation: int, service: RerunDep) -> FileResponse:
    """The shown run as an .rrd, while it is the one shown."""
    path = service.recording_file(generation)
    if path is None or not path.is_file():
        raise HTTPException(404, f"recording {generation} is not shown any more; "
                                 f"GET /api/v1/views says which is")
    return FileResponse(path, media_type=RRD_TYPE, headers=NO_STORE)


async def _tail(live: LiveStream, fh) -> AsyncIterator[bytes]:  # noqa: ANN001 - binary file
    """The file's bytes as they are written, until the drive ends and all is read."""
    try:
        while True:
            ended = live.ended.is_set()  # read before the bytes: nothing written after is lost
            chunk = await anyio.to_thread.run_sync(fh.read, CHUNK)
            if chunk:
                yield chunk
            elif ended:
                return
            else:
                await asyncio.sleep(TAIL_EVERY_S)
    finally:
        fh.close()


@router.get("/live/{token}.rrd")
def read_live(token: str, service: RerunDep) -> StreamingResponse:
    """A live drive's recording, streamed as it grows; the response ends when the drive does."""
    live = service.live_stream(token)
    if live is None:
        raise HTTPException(404, "no live drive with this stream; it may have ended")
    try:
        fh = open(live.path, "rb")  # noqa: SIM115 - closed by the stream
    except FileNotFoundError:
        raise HTTPException(404, "the live drive has not started its recording yet") from None
    return StreamingResponse(_tail(live, fh), media_type=RRD_TYPE, headers=NO_STORE)


__all__ = ["own_origin_only", "router"]
