"""RFC 9457 problem+json errors: one exception type, the handlers that answer with it.

Every 4xx/5xx body of the ``/v1`` API is ``application/problem+json``::

    {"type": "https://render.example/problems/<slug>", "title": ..., "status": ...,
     "detail": ..., "errors": [{"loc": ..., "msg": ...}]}
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from renderer.errors import RenderInputError

PROBLEM_MEDIA_TYPE = "application/problem+json"
PROBLEM_BASE = "urn:render-service:problem:"

log = logging.getLogger("service.problems")

_SLUGS = {
    400: "bad-request",
    401: "unauthorized",
    404: "not-found",
    405: "method-not-allowed",
    406: "not-acceptable",
    408: "request-timeout",
    409: "conflict",
    413: "over-limit",
    415: "unsupported-media-type",
    422: "invalid-input",
    429: "queue-full",
    500: "internal-error",
    503: "unavailable",
    504: "render-timeout",
}


MAX_LISTED_ERRORS = 20
"""Errors a problem lists; the count of the rest is its ``errors_omitted`` member."""


def encodable(value: Any) -> Any:
    """``value`` (strings, lists, dicts of them) with every lone surrogate written as ``\\udXXX``
    text, so that a message quoting the input (a JSON key ``"\\ud800"``) is valid UTF-8."""
    if isinstance(value, str):
        try:
            value.encode("utf-8")
            return value
        except UnicodeEncodeError:
            return value.encode("utf-8", "backslashreplace").decode("utf-8")
    if isinstance(value, list | tuple):
        return [encodable(v) for v in value]
    if isinstance(value, dict):
        return {encodable(k): encodable(v) for k, v in value.items()}
    return value


class ProblemError(Exception):
    """An error answered as problem+json.

    Attributes:
        status: the HTTP status.
        title: one line; ``detail``: what happened in this request.
        errors: ``[{"loc": str | list, "msg": str}]`` naming each field at fault.
        headers: extra response headers (``Retry-After``, ``WWW-Authenticate``, ``Allow``).
        extensions: extra members of the document (RFC 9457 §3.2), e.g. ``{"limit": ...}``.
    """

    def __init__(
        self,
        status: int,
        title: str,
        detail: str = "",
        *,
        errors: list[dict[str, Any]] | None = None,
        headers: dict[str, str] | None = None,
        slug: str | None = None,
        extensions: dict[str, Any] | None = None,
    ):
        super().__init__(detail or title)
        self.extensions = extensions or {}
        self.status = status
        self.title = title
        self.detail = encodable(detail or title)
        errors = errors or []
        if len(errors) > MAX_LISTED_ERRORS:  # a body of junk gets a short answer, not an echo
            self.extensions = {**self.extensions, "errors_omitted": len(errors) - MAX_LISTED_ERRORS}
            errors = errors[:MAX_LISTED_ERRORS]
        self.errors = encodable(errors)
        self.headers = headers or {}
        self.slug = slug or _SLUGS.get(status, "error")

    def body(self) -> dict[str, Any]:
        """The problem document."""
        return {
            "type": PROBLEM_BASE + self.slug,
            "title": self.title,
            "status": self.status,
            "detail": self.detail,
            "errors": self.errors,
            **self.extensions,
        }

    @classmethod
    def from_dict(cls, problem: dict[str, Any], headers: dict[str, str] | None = None):
        """Rebuild from :meth:`body` (problems cross the worker boundary as dicts)."""
        slug = str(problem.get("type", "")).removeprefix(PROBLEM_BASE) or None
        known = {"type", "title", "status", "detail", "errors"}
        return cls(
            int(problem["status"]),
            str(problem["title"]),
            str(problem.get("detail", "")),
            errors=list(problem.get("errors", [])),
            headers=headers,
            slug=slug,
            extensions={k: v for k, v in problem.items() if k not in known},
        )


def problem_from_input_error(exc: RenderInputError) -> ProblemError:
    """A renderer input error (SceneError/SettingsError 422, LimitError 413) as a problem."""
    return ProblemError(exc.status, exc.title, exc.detail, errors=list(exc.errors))


def problem_from_validation(
    exc: ValidationError | RequestValidationError, prefix: tuple[Any, ...] = ()
) -> ProblemError:
    """Pydantic errors as a 422 naming each location (``["settings", "width"]``)."""
    errors = []
    if isinstance(exc, ValidationError):  # not formatting the input: fast on a body of junk
        items = exc.errors(include_url=False, include_context=False, include_input=False)
    else:
        items = exc.errors()
    for item in items:
        if len(errors) > MAX_LISTED_ERRORS:  # the rest are counted, not formatted
            break
        loc = list(prefix) + [p for p in item.get("loc", ()) if p != "body"]
        errors.append({"loc": loc, "msg": str(item.get("msg", "invalid"))})
    total = exc.error_count() if isinstance(exc, ValidationError) else len(items)
    first = errors[0] if errors else {"loc": [], "msg": "invalid"}
    detail = f"{'.'.join(str(p) for p in first['loc'])}: {first['msg']}"
    problem = ProblemError(422, "Invalid input", detail, errors=errors[:MAX_LISTED_ERRORS])
    if total > MAX_LISTED_ERRORS:
        problem.extensions["errors_omitted"] = total - MAX_LISTED_ERRORS
    return problem


def problem_response(problem: ProblemError, *, plain: bool = False) -> JSONResponse:
    """The response for a problem; ``plain`` gives Drake's text/plain under 8 KB instead."""
    if plain:
        text = f"{problem.status} {problem.title}: {problem.detail}"[:8000]
        return PlainTextResponse(text, status_code=problem.status, headers=problem.headers)
    return JSONResponse(
        problem.body(),
        status_code=problem.status,
        headers=problem.headers,
        media_type=PROBLEM_MEDIA_TYPE,
    )


def _is_drake(request: Request) -> bool:
    return request.url.path == "/render"


def install_handlers(app: FastAPI) -> None:
    """Maps every exception the app can raise onto problem+json (or text for Drake)."""

    @app.exception_handler(ProblemError)
    async def _problem(request: Request, exc: ProblemError):
        return problem_response(exc, plain=_is_drake(request))

    @app.exception_handler(RenderInputError)
    async def _input(request: Request, exc: RenderInputError):
        return problem_response(problem_from_input_error(exc), plain=_is_drake(request))

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        return problem_response(problem_from_validation(exc), plain=_is_drake(request))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        headers = dict(exc.headers or {})
        title = {404: "Not found", 405: "Method not allowed"}.get(exc.status_code, "Error")
        detail = exc.detail if isinstance(exc.detail, str) else title
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no resource at {request.url.path}"
        problem = ProblemError(exc.status_code, title, detail, headers=headers)
        return problem_response(problem, plain=_is_drake(request))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        log.exception("unhandled error", extra={"path": request.url.path})
        problem = ProblemError(500, "Internal error", "the service failed; see its logs")
        return problem_response(problem, plain=_is_drake(request))
