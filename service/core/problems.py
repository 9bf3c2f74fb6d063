"""RFC 9457 problem+json errors: one exception type, the handlers that answer with it.

Every 4xx/5xx body of the ``/v1`` API is ``application/problem+json`` (docs/service.md
"Errors", the ``Problem`` schema of the OpenAPI document)::

    {"type": "urn:render-service:problem:<kind>", "title": ..., "status": ...,
     "detail": ..., "errors": [{"loc": ["settings", "width"], "msg": ...}]}

``errors[].loc`` is always an array of path segments (strings, and integers for array
indices) from the top of the request: ``["settings", ...]``, ``["scene", ...]`` (a glTF
path ``/images/0/uri`` is ``["scene", "gltf", "images", 0, "uri"]``, GLB structure
``["scene", "glb", "header", "magic"]``), ``["assets", i]``, ``["variants", i, field]``
(``POST /v1/compare``), ``["query", name]``,
``["header", name]``, ``["path", name]``, ``["body"]``.
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from renderer.errors import RenderInputError, loc_path

PROBLEM_MEDIA_TYPE = "application/problem+json"
PROBLEM_BASE = "urn:render-service:problem:"

log = logging.getLogger("service.problems")

# One kind of mistake, one problem type, one title (docs/service.md "Errors"): the type's
# slug -> (status, title). The title never varies within a type; ``detail`` says what happened.
KINDS: dict[str, tuple[int, str]] = {
    "bad-request": (400, "Bad request"),
    "unauthorized": (401, "Unauthorized"),
    "not-found": (404, "Not found"),
    "method-not-allowed": (405, "Method not allowed"),
    "not-acceptable": (406, "Not acceptable"),
    "request-timeout": (408, "Request timeout"),
    "conflict": (409, "Conflict"),
    "cancelled": (409, "Cancelled"),
    "over-limit": (413, "Over a configured limit"),
    "unsupported-media-type": (415, "Unsupported media type"),
    "invalid-request": (422, "Invalid request"),
    "invalid-settings": (422, "Invalid settings"),
    "invalid-scene": (422, "Invalid scene"),
    "idempotency-key-reused": (422, "Idempotency-Key reused"),
    "queue-full": (429, "Queue full"),
    "limit-reached": (429, "Limit reached"),
    "client-closed": (499, "Client closed request"),
    "internal-error": (500, "Internal error"),
    "worker-died": (500, "Worker died"),
    "interrupted": (500, "Interrupted"),
    "unavailable": (503, "Unavailable"),
    "disk-full": (503, "Data disk full"),
    "render-timeout": (504, "Render time limit"),
}

_BY_STATUS = {
    400: "bad-request",
    401: "unauthorized",
    404: "not-found",
    405: "method-not-allowed",
    406: "not-acceptable",
    408: "request-timeout",
    409: "conflict",
    413: "over-limit",
    415: "unsupported-media-type",
    422: "invalid-request",
    429: "queue-full",
    499: "client-closed",
    500: "internal-error",
    503: "unavailable",
    504: "render-timeout",
}

# A 422 is about the part of the request its first error's loc starts with.
_PART_KIND = {
    "settings": "invalid-settings",
    "query": "invalid-settings",
    "variants": "invalid-settings",
    "preset": "invalid-settings",
    "scene": "invalid-scene",
    "assets": "invalid-scene",
}

# What pydantic puts before the message of an error raised in a validator.
_PYDANTIC_PREFIXES = ("Value error, ", "Assertion failed, ")


def clean_msg(msg: Any) -> str:
    """An error message without pydantic's "Value error, " decoration."""
    text = str(msg)
    for prefix in _PYDANTIC_PREFIXES:
        text = text.replace(prefix, "")
    return text


def normalize_errors(errors: list[dict[str, Any]] | None) -> list[dict[str, Any]]:
    """Every error as ``{"loc": [segments], "msg": str}`` (see :func:`loc_path`)."""
    out = []
    for item in errors or []:
        out.append({"loc": loc_path(item.get("loc", [])), "msg": clean_msg(item.get("msg", ""))})
    return out


def loc_text(loc: list[Any]) -> str:
    """``["settings", "camera", "eye"]`` as ``settings.camera.eye`` (for one-line details)."""
    return ".".join(str(p) for p in loc)


def problem_kind(status: int, slug: str | None, errors: list[dict[str, Any]]) -> str:
    """The problem type of an error: the slug given, else by status (a 422 by the request part
    its first error names)."""
    if slug and slug in KINDS:
        return slug
    if status == 422 and errors and errors[0]["loc"]:
        return _PART_KIND.get(str(errors[0]["loc"][0]), "invalid-request")
    if status in _BY_STATUS:
        return _BY_STATUS[status]
    return slug or "error"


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
    """An error answered as problem+json: the one builder of every error the service sends.

    The type and title come from :data:`KINDS` (the slug given, else the status; a 422 from
    the part of the request its first error names), so that one kind of mistake always has
    one title; ``title`` passed in is used only for a status outside the table. Every
    ``errors[].loc`` is a JSON array of path segments (:func:`loc_path`), every message free
    of pydantic's decoration.

    Attributes:
        status: the HTTP status.
        title: one line per kind; ``detail``: what happened in this request.
        errors: ``[{"loc": [str | int, ...], "msg": str}]`` naming each field at fault.
        headers: extra response headers (``Retry-After``, ``WWW-Authenticate``, ``Allow``).
        extensions: extra members of the document (RFC 9457 §3.2), e.g. ``{"limit": ...}``.
    """

    def __init__(
        self,
        status: int,
        title: str = "",
        detail: str = "",
        *,
        errors: list[dict[str, Any]] | None = None,
        headers: dict[str, str] | None = None,
        slug: str | None = None,
        extensions: dict[str, Any] | None = None,
    ):
        given = errors or []
        omitted = max(0, len(given) - MAX_LISTED_ERRORS)  # junk gets a short answer, no echo
        self.errors = encodable(normalize_errors(given[:MAX_LISTED_ERRORS]))
        self.slug = problem_kind(status, slug, self.errors)
        self.status = status
        self.title = KINDS[self.slug][1] if self.slug in KINDS else (title or "Error")
        self.detail = encodable(clean_msg(detail or title or self.title))
        super().__init__(self.detail)
        self.extensions = extensions or {}
        if omitted:
            self.extensions = {**self.extensions, "errors_omitted": omitted}
        self.headers = headers or {}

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


def problem_body(
    status: int,
    detail: str,
    errors: list[dict[str, Any]] | None = None,
    *,
    slug: str | None = None,
) -> dict[str, Any]:
    """The problem document (a plain dict: what a worker hands back across processes)."""
    return ProblemError(status, "", detail, errors=errors, slug=slug).body()


def problem_from_input_error(exc: RenderInputError) -> ProblemError:
    """A renderer input error (SceneError/SettingsError 422, LimitError 413) as a problem."""
    errors = normalize_errors(list(exc.errors))
    if not errors:
        return ProblemError(exc.status, "", exc.detail)
    return ProblemError(exc.status, "", details(errors), errors=errors)


def details(errors: list[dict[str, Any]], most: int = 10) -> str:
    """``loc: msg`` of each error (the first ``most``), joined by ``; ``."""
    parts = [f"{loc_text(e['loc'])}: {e['msg']}" if e["loc"] else e["msg"] for e in errors]
    more = f"; and {len(parts) - most} more" if len(parts) > most else ""
    return "; ".join(parts[:most]) + more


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
        if len(errors) >= MAX_LISTED_ERRORS:  # the rest are counted, not formatted
            break
        loc = list(prefix) + [p for p in item.get("loc", ()) if p != "body"]
        errors.append({"loc": loc, "msg": clean_msg(item.get("msg", "invalid"))})
    total = exc.error_count() if isinstance(exc, ValidationError) else len(items)
    detail = details(errors) if errors else "invalid"
    if total > len(errors):
        detail += f" ({total} errors in all)"
    problem = ProblemError(422, "", detail, errors=errors[:MAX_LISTED_ERRORS])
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
        if exc.status_code == 405 and detail == "Method Not Allowed":
            detail = f"{request.method} is not allowed on {request.url.path}"
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no resource at {request.url.path}"
        problem = ProblemError(exc.status_code, title, detail, headers=headers)
        return problem_response(problem, plain=_is_drake(request))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        log.exception("unhandled error", extra={"path": request.url.path})
        problem = ProblemError(500, "", "the service failed; see its logs")
        return problem_response(problem, plain=_is_drake(request))
