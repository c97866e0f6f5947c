"""The FastAPI app: the versioned JSON API under /api/v1, and the web page at /.

`create_app(settings)` builds everything from its arguments (nothing at import time), so tests
and `multinet-view serve` make apps on any workspace. Typed errors from the library become 4xx
answers with their message as the reason; the API never answers 500 to bad input.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from multinet.labels import LabelFormatError, StaleLabelsError
from multinet.runs import RunFormatError
from viewer.framing import NoFramingMiddleware
from viewer.jobs import JobNotFound, QueueFullError
from viewer.live import ModelError, ModelNotFound
from viewer.loopback import is_loopback, trusted_hosts
from viewer.routers import ROUTERS
from viewer.routers.rerun import router as rerun_router
from viewer.schemas import ErrorPublic
from viewer.services import Services
from viewer.settings import Settings
from viewer.store import RunNotFound
from viewer.workspace import OutsideWorkspaceError, web_dir

API_PREFIX = "/api/v1"
PLACEHOLDER = """<!doctype html><html><head><meta charset="utf-8">
<title>multinet-view</title></head><body><h1>multinet-view</h1>
<p>The web page (web/index.html) is not in this checkout yet.
The API is at <a href="/api/v1/docs">/api/v1/docs</a>.</p></body></html>"""

# library errors -> status; the message is the reason
ERROR_STATUS: tuple[tuple[type[Exception], int], ...] = (
    (RunNotFound, 404),
    (ModelNotFound, 404),
    (JobNotFound, 404),
    (OutsideWorkspaceError, 404),
    (StaleLabelsError, 409),
    (RunFormatError, 422),
    (LabelFormatError, 422),
    (ModelError, 422),
    (QueueFullError, 429),
)


def create_app(settings: Settings, services: Services | None = None) -> FastAPI:
    """The app for one workspace; services start with the app and stop with it."""
    services = services or Services.create(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services.start()
        try:
            yield
        finally:
            services.close()

    app = FastAPI(
        title="multinet-view",
        summary="Runs, labels, models, predictions, jobs and recordings of a MultiNet workspace.",
        version="1",
        openapi_url=f"{API_PREFIX}/openapi.json",
        docs_url=f"{API_PREFIX}/docs",
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.services = services
    if is_loopback(settings.host):  # refuse DNS-rebinding pages that reach a loopback server
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=trusted_hosts())
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    app.add_middleware(NoFramingMiddleware)  # outermost: every answer, refusals included
    for router in (*ROUTERS, rerun_router):  # rerun: the web viewer and its recordings
        app.include_router(router, prefix=API_PREFIX)
    _add_error_handlers(app)
    _use_one_error_shape(app)
    _mount_web(app)
    return app


class BodyTooLarge(HTTPException):
    """A request body over the limit: 413 with the limit in the reason."""

    def __init__(self, max_bytes: int) -> None:
        super().__init__(
            413, f"the request body is larger than the {max_bytes} bytes this server accepts"
        )


class BodyLimitMiddleware:
    """Refuse request bodies larger than `max_bytes` (413) before they are read whole.

    A declared Content-Length over the limit is refused at once; a chunked body is counted as
    it arrives and refused at the first byte over. Without it, an 80 MB JSON body to
    /views/select took 52.7 s of parsing, and the 422 that followed echoed all of it.
    Hand-written (40 lines) because `FastAPI(max_body_size=)` exists only from 0.168, and this
    project supports FastAPI 0.110 and later.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_bytes):
            error = BodyTooLarge(self.max_bytes)
            response = JSONResponse({"detail": error.detail}, status_code=413)
            await response(scope, receive, send)
            return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        await self.app(scope, counted, send)


def _add_error_handlers(app: FastAPI) -> None:
    def handler(status: int):
        async def handle(request: Request, exc: Exception) -> JSONResponse:
            return JSONResponse({"detail": str(exc)}, status_code=status)

        return handle

    for exc_type, status in ERROR_STATUS:
        app.add_exception_handler(exc_type, handler(status))


def validation_detail(errors: list[dict]) -> str:
    """FastAPI's list of validation errors as one sentence: `index: Input should be ...`."""
    parts = []
    for e in errors:
        loc = ".".join(str(x) for x in e.get("loc", ())[1:]) or "request"
        parts.append(f"{loc}: {e.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


MAX_ECHO = 200  # characters of a bad input a 422 repeats back
_ECHO = reprlib.Repr()  # keyword arguments only from Python 3.12
_ECHO.maxlevel, _ECHO.maxdict, _ECHO.maxlist, _ECHO.maxtuple = 3, 6, 6, 6
_ECHO.maxstring, _ECHO.maxlong, _ECHO.maxother = MAX_ECHO, 40, MAX_ECHO


def brief(value: Any) -> Any:
    """A bad input as a 422 may repeat it: small values as they are, large ones as a short repr.

    reprlib bounds the work by depth and length, so a megabyte of nested lists costs no more
    than a small one.
    """
    text = _ECHO.repr(value)
    if isinstance(value, float) and not math.isfinite(value):
        return text  # NaN and infinity are not JSON: echoed as text, never a 500
    if value is None or isinstance(value, (bool, int, float)) and len(text) < 40:
        return value
    if isinstance(value, str):
        return value if len(value) <= MAX_ECHO else f"{value[:MAX_ECHO]}... ({len(value)} chars)"
    small = "..." not in text and len(text) <= MAX_ECHO
    return value if small and _finite(value) else text[: MAX_ECHO + 20]


def _finite(value: Any) -> bool:
    """No NaN or infinity anywhere in a small JSON value (JSON cannot encode them)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    return True


def _use_one_error_shape(app: FastAPI) -> None:
    """422 from validation looks like every other error: `detail` a string (plus `errors`).

    The web page shows `detail` whatever went wrong; the OpenAPI spec says the same.
    """

    async def handle(request: Request, exc: RequestValidationError) -> JSONResponse:
        trimmed = [{**e, "input": brief(e["input"])} if "input" in e else e for e in exc.errors()]
        errors = jsonable_encoder(trimmed)
        body = {"detail": validation_detail(errors), "errors": errors}
        return JSONResponse(body, status_code=422)

    app.add_exception_handler(RequestValidationError, handle)  # type: ignore[arg-type]

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                                 routes=app.routes)
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            components["HTTPValidationError"] = ErrorPublic.model_json_schema()
            components.pop("ValidationError", None)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


def _mount_web(app: FastAPI) -> None:
    """web/ at /, as plain files; a short page until web/index.html exists."""
    web = web_dir()

    @app.get("/", include_in_schema=False)
    def read_index() -> Response:
        index = web / "index.html"
        if index.is_file():
            return FileResponse(index, media_type="text/html")
        return HTMLResponse(PLACEHOLDER)

    if web.is_dir():
        app.mount("/", StaticFiles(directory=web, html=True), name="web")
