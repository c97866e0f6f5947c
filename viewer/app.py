"""The FastAPI app: the versioned JSON API under /api/v1, and the web page at /.

`create_app(settings)` builds everything from its arguments (nothing at import time), so tests
and `multinet-view serve` make apps on any workspace. Typed errors from the library become 4xx
answers with their message as the reason; the API never answers 500 to bad input.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware

from multinet.labels import LabelFormatError, StaleLabelsError
from multinet.runs import RunFormatError
from viewer.jobs import JobNotFound
from viewer.live import ModelError, ModelNotFound
from viewer.routers import ROUTERS
from viewer.routers.rerun import router as rerun_router
from viewer.schemas import ErrorPublic
from viewer.services import Services
from viewer.settings import Settings
from viewer.store import RunNotFound
from viewer.workspace import OutsideWorkspaceError, web_dir

API_PREFIX = "/api/v1"
LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")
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
    if settings.host in LOOPBACK:  # refuse DNS-rebinding pages that reach a loopback server
        app.add_middleware(
            TrustedHostMiddleware, allowed_hosts=["127.0.0.1", "localhost", "[::1]", "::1"]
        )
    for router in (*ROUTERS, rerun_router):  # rerun: the web viewer and its recordings
        app.include_router(router, prefix=API_PREFIX)
    _add_error_handlers(app)
    _use_one_error_shape(app)
    _mount_web(app)
    return app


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


def _use_one_error_shape(app: FastAPI) -> None:
    """422 from validation looks like every other error: `detail` a string (plus `errors`).

    The web page shows `detail` whatever went wrong; the OpenAPI spec says the same.
    """

    async def handle(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = jsonable_encoder(exc.errors())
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
