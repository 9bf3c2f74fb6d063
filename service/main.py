"""The app factory: ``create_app()`` builds the FastAPI app whose lifespan owns the worker pool.

Run it with ``python -m service`` or ``uvicorn --factory service.main:create_app``.
"""

from __future__ import annotations

import logging
import time
import uuid
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service import __version__
from service.api.deps import require_api_key
from service.api.openapi import install_openapi
from service.api.routes import compare, docs, drake, health, jobs, render
from service.core.config import ServiceSettings, get_settings
from service.core.logging import configure_logging, request_id_var
from service.core.problems import install_handlers
from service.core.runtime import Runtime
from service.core.store import DataDirError

log = logging.getLogger("service")

DESCRIPTION = """A CPU rasterizing render service: glTF 2.0 and native JSON scenes to PNG/EXR
images and depth maps. Errors are `application/problem+json` (RFC 9457); Drake's glTF
render-server protocol is served at `POST /render`."""


class RequestContextMiddleware:
    """Gives each request an id (``X-Request-ID``, echoed), logs it as JSON and counts it."""

    def __init__(self, app: ASGIApp, fastapi_app: FastAPI):
        self.app = app
        self.fastapi_app = fastapi_app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        supplied = headers.get(b"x-request-id", b"").decode("latin-1")
        request_id = (
            supplied if 0 < len(supplied) <= 128 and supplied.isprintable() else (uuid.uuid4().hex)
        )
        token = request_id_var.set(request_id)
        started = time.perf_counter()
        status = 500

        async def send_wrapper(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                message.setdefault("headers", [])
                message["headers"] = list(message["headers"]) + [
                    (b"x-request-id", request_id.encode("latin-1"))
                ]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            elapsed = time.perf_counter() - started
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            runtime = getattr(self.fastapi_app.state, "runtime", None)
            if runtime is not None:
                runtime.metrics.requests.labels(scope["method"], template, str(status)).inc()
                runtime.metrics.latency.labels(template).observe(elapsed)
            extra = {
                "method": scope["method"],
                "path": scope["path"],
                "status": status,
                "duration_ms": round(elapsed * 1000, 3),
            }
            who = (scope.get("state") or {}).get("principal")
            if who is not None:
                extra["key"] = who.name  # the key's name, never the key
            log.info("request", extra=extra)
            request_id_var.reset(token)


def create_app(settings: ServiceSettings | None = None) -> FastAPI:
    """Builds the app; the lifespan starts the worker pool and the job dispatcher."""
    settings = settings or get_settings()
    configure_logging(settings.log_level)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        try:
            runtime = Runtime(settings)
        except DataDirError as exc:  # one clear line, not a traceback
            log.error("cannot start: %s", exc)
            raise SystemExit(f"cannot start: {exc}") from None
        app.state.runtime = runtime
        await runtime.start()
        log.info(
            "service ready", extra={"workers": settings.workers, "data_dir": str(settings.data_dir)}
        )
        try:
            yield
        finally:
            await runtime.stop()
            log.info("service stopped")

    app = FastAPI(
        title="Render service",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        openapi_url=None,  # served by routes/docs.py, byte for byte openapi/openapi.json
        openapi_tags=[
            {"name": "render", "description": "synchronous renders"},
            {"name": "jobs", "description": "queued renders with stored outputs"},
            {"name": "drake", "description": "Drake's glTF render-server protocol"},
            {"name": "operations", "description": "health, readiness, metrics"},
        ],
    )
    install_handlers(app)
    secured = [Depends(require_api_key)]
    app.include_router(render.router, dependencies=secured)
    app.include_router(compare.router, dependencies=secured)
    app.include_router(jobs.router, dependencies=secured)
    app.include_router(drake.router, dependencies=secured)
    app.include_router(health.router)
    app.include_router(docs.router)
    app.mount("/static", StaticFiles(directory=docs.STATIC_DIR), name="static")
    install_openapi(app)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type", "Idempotency-Key", "X-Request-ID"],
            expose_headers=[
                "Location",
                "Retry-After",
                "X-Render-Time-Ms",
                "X-Triangles",
                "X-Request-ID",
            ],
        )
    app.add_middleware(RequestContextMiddleware, fastapi_app=app)
    return app
