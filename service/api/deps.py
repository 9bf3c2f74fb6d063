"""Request dependencies: the app's state, bearer-token auth, bounded body reading, and the
three request forms of ``POST /v1/render`` and ``POST /v1/jobs`` parsed into one shape."""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import json
import re
from dataclasses import dataclass, field
from typing import Any

from fastapi import Request
from pydantic import ValidationError
from starlette.datastructures import UploadFile
from starlette.requests import ClientDisconnect

from renderer.batch import check_batch
from renderer.errors import RenderInputError
from renderer.settings import RenderSettings, check_limits, inline_image_assets
from service.api.json_depth import base64_glb_json_chunk, glb_json_chunk, json_depth
from service.core.keys import Principal
from service.core.logging import key_name_var
from service.core.problems import ProblemError, problem_from_input_error, problem_from_validation

JSON_TYPES = ("application/json",)
MULTIPART = "multipart/form-data"
GLB = "model/gltf-binary"
GLTF_JSON = "model/gltf+json"
ACCEPTED_TYPES = (*JSON_TYPES, MULTIPART, GLB, GLTF_JSON)

# Settings that may be given as query parameters with a raw model/gltf-* body.
QUERY_INT = ("width", "height", "samples", "scene")
QUERY_BOOL = ("cull_backfaces", "shadows", "headlight")
QUERY_FLOAT = ("exposure",)
QUERY_STR = (
    "shading",
    "reflectance",
    "tone_mapping",
    "environment",
    "visibility",
    "rasterizer",
    "interpolation",
    "texture_filter",
    "format",
    "color_space",
)
QUERY_LIST = ("outputs",)
QUERY_SETTINGS = QUERY_INT + QUERY_BOOL + QUERY_FLOAT + QUERY_STR + QUERY_LIST
# A turntable batch with a raw body (jobs only): query name -> settings.turntable field.
QUERY_TURNTABLE = {
    "turntable": "frames",
    "turntable_axis": "axis",
    "turntable_elevation_deg": "elevation_deg",
}
_INT_RE = re.compile(r"^[+-]?\d{1,12}$")


def state(request: Request) -> Any:
    """The app's runtime state (settings, pool, store, metrics) set by the lifespan."""
    return request.app.state.runtime


def bearer_token(request: Request) -> str:
    """The token of ``Authorization: Bearer <token>`` ('' when there is none)."""
    scheme, _, token = request.headers.get("authorization", "").partition(" ")
    return token.strip() if scheme.lower() == "bearer" else ""


def unauthorized() -> ProblemError:
    return ProblemError(
        401,
        "Unauthorized",
        "a valid API key is required: 'Authorization: Bearer <key>'",
        headers={"WWW-Authenticate": 'Bearer realm="render"'},
    )


async def require_api_key(request: Request) -> None:
    """With keys configured, requires ``Authorization: Bearer <key>`` (401) and takes a token
    of the key's request bucket (429); the caller is ``request.state.principal`` (None
    without keys: a private deployment where every caller sees every job).

    Every configured key is compared in constant time, so timing reveals nothing.
    """
    runtime = request.app.state.runtime
    request.state.principal = None
    if not runtime.keys.enabled:
        return
    who = runtime.keys.authenticate(bearer_token(request))
    if who is None:
        raise unauthorized()
    request.state.principal = who
    key_name_var.set(who.name)
    runtime.metrics.key_requests.labels(who.name).inc()
    runtime.quotas.take_request(who)


def principal(request: Request) -> Principal | None:
    """The caller set by :func:`require_api_key` (None: no keys configured)."""
    return getattr(request.state, "principal", None)


def require_metrics_key(request: Request) -> None:
    """``RENDER_METRICS_KEY``, when set, guards ``/metrics`` (401 without it)."""
    wanted = request.app.state.runtime.settings.metrics_key
    if wanted and not hmac.compare_digest(bearer_token(request).encode(), wanted.encode()):
        raise unauthorized()


async def read_body(request: Request, max_bytes: int, timeout_s: float | None = None) -> bytes:
    """The request body, refused with 413 as soon as it passes ``max_bytes`` (chunked too),
    and with 408 when it takes longer than ``timeout_s`` to arrive (a stalled client)."""
    if timeout_s is None:
        timeout_s = request.app.state.runtime.settings.body_timeout_seconds
    declared = request.headers.get("content-length")
    if declared is not None:
        if not declared.isdigit():
            raise ProblemError(400, "Bad request", "Content-Length is not a number")
        if int(declared) > max_bytes:
            raise _too_big(max_bytes)
    chunks: list[bytes] = []
    size = 0
    try:
        async with asyncio.timeout(timeout_s):
            async for chunk in request.stream():
                size += len(chunk)
                if size > max_bytes:
                    raise _too_big(max_bytes)
                chunks.append(chunk)
    except ClientDisconnect:  # the client hung up mid-upload: its fault, not a 5xx
        request.app.state.runtime.metrics.client_disconnects.labels("upload").inc()
        raise client_closed("the client hung up before its body arrived") from None
    except TimeoutError:
        raise ProblemError(
            408,
            "Request timeout",
            f"the body did not arrive within {timeout_s:g} s",
            errors=[{"loc": ["body"], "msg": "too slow"}],
        ) from None
    body = b"".join(chunks)
    request._body = body  # later request.form() parses this instead of the spent stream
    return body


def client_closed(detail: str) -> ProblemError:
    """499 (nginx's "client closed request"): recorded, never answered to anyone."""
    return ProblemError(499, "Client closed request", detail, slug="client-closed")


def _too_big(max_bytes: int) -> ProblemError:
    return ProblemError(
        413,
        "Request body too large",
        f"the body is over RENDER_MAX_BODY_BYTES = {max_bytes} bytes",
        errors=[{"loc": ["body"], "msg": f"over {max_bytes} bytes"}],
    )


def media_type(request: Request) -> str:
    """The request's media type without parameters, lower case ('' when absent)."""
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


@dataclass
class ParsedRender:
    """A render request in any of its forms.

    Attributes:
        settings: the validated settings.
        source: ``"document"`` (JSON scene) or ``"file"`` (uploaded/raw scene file).
        document: the JSON scene (``{"gltf"}``, ``{"glb"}`` or native) when source is document.
        document_bytes: that scene as JSON text (what a job stores).
        scene_bytes, filename: the scene file when source is file.
        assets: uploaded files by name.
        digest: SHA-256 over everything above (for Idempotency-Key reuse checks).
        extra: the route's own members named by ``extra`` (JSON values from a JSON body,
            text from a multipart part or the query string).
    """

    settings: RenderSettings
    source: str
    document: dict[str, Any] | None = None
    document_bytes: bytes | None = None
    scene_bytes: bytes | None = None
    filename: str = "scene.glb"
    assets: dict[str, bytes] = field(default_factory=dict)
    digest: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def check_depth(text: bytes | str, loc: list[Any], max_depth: int) -> None:
    """400 naming ``RENDER_MAX_JSON_DEPTH`` when ``text`` nests deeper (before it is parsed)."""
    depth = json_depth(text)
    if depth > max_depth:
        where = ".".join(map(str, loc)) or "body"
        raise ProblemError(
            400,
            "JSON nested too deeply",
            f"{where} nests arrays and objects {depth} deep, over RENDER_MAX_JSON_DEPTH ="
            f" {max_depth}",
            errors=[{"loc": loc, "msg": f"nested deeper than {max_depth}"}],
            extensions={"limit": "max_json_depth", "max_json_depth": max_depth},
        )


def check_scene_file_depth(data: bytes, loc: list[Any], max_depth: int) -> None:
    """The depth of an uploaded scene file's JSON: a GLB's JSON chunk, else the text."""
    chunk = glb_json_chunk(data)
    check_depth(chunk if chunk is not None else data, loc, max_depth)


def _loads(text: bytes | str, loc: list[Any], max_depth: int | None = None) -> Any:
    if max_depth is not None:
        check_depth(text, loc, max_depth)
    try:
        return json.loads(text)
    except RecursionError:
        raise ProblemError(
            400,
            "Bad request",
            "the JSON is nested too deeply",
            errors=[{"loc": loc, "msg": "nested too deeply"}],
        ) from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise ProblemError(
            400,
            "Bad request",
            f"{'.'.join(map(str, loc)) or 'body'} is not valid JSON: {exc}",
            errors=[{"loc": loc, "msg": str(exc)}],
        ) from None


def validate_settings(
    raw: Any, limits: Any, *, strict: bool = True, for_job: bool = False
) -> RenderSettings:
    """Settings from JSON (strict types) or query strings (converted), limits checked (413).

    A batch (``frames``, ``turntable``) is a job's only (``for_job``; else 422): each frame
    is validated and the batch limits checked (``renderer.batch.check_batch``)."""
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ProblemError(
            422,
            "Invalid settings",
            "settings must be a JSON object",
            errors=[{"loc": ["settings"], "msg": "must be an object"}],
        )
    try:
        settings = RenderSettings.model_validate(raw, strict=strict)
    except ValidationError as exc:
        raise problem_from_validation(exc, ("settings",)) from None
    if settings.is_batch and not for_job:
        field_name = "frames" if settings.frames is not None else "turntable"
        raise ProblemError(
            422,
            "Invalid settings",
            f"settings.{field_name}: a batch renders as a job (POST /v1/jobs), not at once",
            errors=[{"loc": ["settings", field_name], "msg": "batches are jobs"}],
        )
    try:
        check_limits(settings, limits)
        check_batch(settings, limits, strict=strict)
    except RenderInputError as exc:
        raise problem_from_input_error(exc) from None
    return settings


def check_scene_shape(scene: Any) -> None:
    """The JSON scene is one of ``{"gltf": {...}}``, ``{"glb": "..."}`` or a native object.

    Deeper validation is the loader's (in the worker); this catches the shape errors early.
    """
    if not isinstance(scene, dict):
        raise ProblemError(
            422,
            "Invalid scene",
            "scene must be a JSON object",
            errors=[{"loc": ["scene"], "msg": "must be an object"}],
        )
    if "gltf" in scene or "glb" in scene:
        key = "gltf" if "gltf" in scene else "glb"
        if len(scene) != 1:
            extra = sorted(set(scene) - {key})
            raise ProblemError(
                422,
                "Invalid scene",
                f"a {key} scene has no other keys (found {extra})",
                errors=[{"loc": ["scene", extra[0]], "msg": "unexpected key"}],
            )
        value = scene[key]
        wanted = dict if key == "gltf" else str
        if not isinstance(value, wanted):
            kind = "an object" if key == "gltf" else "a base64 string"
            raise ProblemError(
                422,
                "Invalid scene",
                f"scene.{key} must be {kind}",
                errors=[{"loc": ["scene", key], "msg": f"must be {kind}"}],
            )


def _query_extra(request: Request, extra: tuple[str, ...]) -> dict[str, Any]:
    """The route's own query parameters (``extra``), as text (the last one given)."""
    return {name: request.query_params[name] for name in extra if name in request.query_params}


def _query_settings(
    request: Request, extra: tuple[str, ...] = (), for_job: bool = False
) -> dict[str, Any]:
    """Scalar settings from the query string, converted strictly (``true``/``false``, digits);
    with ``for_job``, a turntable's too."""
    out: dict[str, Any] = {}
    errors = []
    for name in request.query_params:
        if name in extra:
            continue
        if for_job and name in QUERY_TURNTABLE:
            values = request.query_params.getlist(name)
            if len(values) > 1:
                errors.append({"loc": ["query", name], "msg": "given more than once"})
                continue
            value: Any = values[0]
            if name == "turntable" and _INT_RE.match(value):
                value = int(value)
            elif name == "turntable_elevation_deg":
                try:
                    value = float(value)
                except ValueError:
                    errors.append({"loc": ["query", name], "msg": "must be a number"})
                    continue
            out.setdefault("turntable", {})[QUERY_TURNTABLE[name]] = value
            continue
        if name not in QUERY_SETTINGS:
            errors.append({"loc": ["query", name], "msg": "unknown setting"})
            continue
        values = request.query_params.getlist(name)
        if name in QUERY_LIST:
            out[name] = [v for item in values for v in item.split(",") if v]
            continue
        if len(values) > 1:
            errors.append({"loc": ["query", name], "msg": "given more than once"})
            continue
        value = values[0]
        if name in QUERY_INT:
            if not _INT_RE.match(value):
                errors.append({"loc": ["query", name], "msg": "must be an integer"})
                continue
            out[name] = int(value)
        elif name in QUERY_BOOL:
            if value not in ("true", "false"):
                errors.append({"loc": ["query", name], "msg": "must be true or false"})
                continue
            out[name] = value == "true"
        elif name in QUERY_FLOAT:
            try:
                out[name] = float(value)
            except ValueError:
                errors.append({"loc": ["query", name], "msg": "must be a number"})
                continue
        else:
            out[name] = value
    if errors:
        first = errors[0]
        raise ProblemError(
            422, "Invalid settings", f"query.{first['loc'][1]}: {first['msg']}", errors=errors
        )
    return out


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


async def parse_render_request(
    request: Request, *, for_job: bool = False, extra: tuple[str, ...] = ()
) -> ParsedRender:
    """Reads and validates a render request in any of the three forms (400/413/415/422).

    ``for_job``: also serialize a JSON scene for storage and fingerprint the request (for
    Idempotency-Key checks); a synchronous render needs neither (its digest is ""). ``extra``:
    the names of more members the route reads itself (``POST /v1/compare``'s ``variants``):
    top-level keys of a JSON body, text parts of a multipart body, query parameters with a
    raw body; they come back unparsed in :attr:`ParsedRender.extra`.
    """
    runtime = request.app.state.runtime
    limits = runtime.settings.limits
    kind = media_type(request)
    if kind not in ACCEPTED_TYPES:
        raise ProblemError(
            415,
            "Unsupported media type",
            f"Content-Type {kind or '(none)'!r} is not one of {', '.join(ACCEPTED_TYPES)}",
            errors=[{"loc": ["header", "content-type"], "msg": "unsupported"}],
        )
    raw_body = kind in (GLB, GLTF_JSON)
    query_names = (*QUERY_SETTINGS, *QUERY_TURNTABLE, *extra)
    if not raw_body and any(name in query_names for name in request.query_params):
        raise ProblemError(
            422,
            "Invalid settings",
            "query-string settings go with model/gltf-binary bodies; put them in the body",
            errors=[{"loc": ["query"], "msg": "settings belong in the body"}],
        )
    body = await read_body(request, runtime.settings.max_body_bytes)
    depth = runtime.settings.max_json_depth
    if kind in JSON_TYPES:
        return await _parse_json(body, limits, for_job, depth, extra)
    if kind == MULTIPART:
        return await _parse_multipart(request, body, limits, depth, extra, for_job)
    if not body:
        raise ProblemError(
            422, "Invalid scene", "the body is empty", errors=[{"loc": ["scene"], "msg": "empty"}]
        )
    await _off_loop(len(body), check_scene_file_depth, body, ["body"], depth)
    raw = _query_settings(request, extra, for_job)
    settings = validate_settings(raw, limits, strict=False, for_job=for_job)
    filename = "scene.glb" if kind == GLB else "scene.gltf"
    return ParsedRender(
        extra=_query_extra(request, extra),
        settings=settings,
        source="file",
        scene_bytes=body,
        filename=filename,
        digest=_digest(kind.encode(), body, settings.model_dump_json().encode()) if for_job else "",
    )


async def _off_loop(size: int, fn: Any, /, *args: Any) -> Any:
    """``fn(*args)``: in a thread when ``size`` bytes make it slow, else right here."""
    if size > 1 << 20:
        return await asyncio.to_thread(fn, *args)
    return fn(*args)


async def _parse_json(
    body: bytes, limits: Any, for_job: bool, max_depth: int, extra: tuple[str, ...] = ()
) -> ParsedRender:
    big = len(body) > 1 << 20
    doc = await _off_loop(len(body), _loads, body, ["body"], max_depth)
    if not isinstance(doc, dict):
        raise ProblemError(
            422,
            "Invalid request",
            'the body must be a JSON object {"scene", "settings"}',
            errors=[{"loc": ["body"], "msg": "must be an object"}],
        )
    unknown = sorted(set(doc) - {"scene", "settings", *extra})
    if unknown:
        raise ProblemError(
            422,
            "Invalid request",
            f"unknown top-level keys {unknown}",
            errors=[{"loc": [k], "msg": "unknown key"} for k in unknown],
        )
    if "scene" not in doc:
        raise ProblemError(
            422,
            "Invalid request",
            "scene is required",
            errors=[{"loc": ["scene"], "msg": "required"}],
        )
    settings = validate_settings(doc.get("settings"), limits, for_job=for_job)
    scene = doc["scene"]
    check_scene_shape(scene)
    if isinstance(scene, dict) and isinstance(scene.get("glb"), str):
        chunk = base64_glb_json_chunk(scene["glb"])
        if chunk is not None:
            check_depth(chunk, ["scene", "glb"], max_depth)
    extras = {name: doc[name] for name in extra if name in doc}
    if not for_job:
        return ParsedRender(settings=settings, source="document", document=scene, extra=extras)
    if big:
        scene_json = await asyncio.to_thread(_dumps, scene)
    else:
        scene_json = _dumps(scene)
    return ParsedRender(
        settings=settings,
        source="document",
        document=scene,
        document_bytes=scene_json,
        digest=_digest(b"json", scene_json, settings.model_dump_json().encode()),
    )


def _dumps(value: Any) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode()


def _safe_name(name: str | None) -> str:
    return (name or "").replace("\\", "/").rsplit("/", 1)[-1]


async def _parse_multipart(
    request: Request,
    body: bytes,
    limits: Any,
    max_depth: int,
    extra: tuple[str, ...] = (),
    for_job: bool = False,
) -> ParsedRender:
    try:
        form = await request.form(max_files=1000, max_fields=100, max_part_size=16 << 20)
    except Exception as exc:  # python-multipart / starlette raise several kinds
        raise ProblemError(
            400,
            "Bad request",
            f"the multipart body could not be parsed: {exc}",
            errors=[{"loc": ["body"], "msg": str(exc)}],
        ) from None
    try:
        unknown = sorted({k for k in form if k not in ("scene", "assets", "settings", *extra)})
        if unknown:
            raise ProblemError(
                422,
                "Invalid request",
                f"unknown form parts {unknown}",
                errors=[{"loc": [k], "msg": "unknown part"} for k in unknown],
            )
        scenes = form.getlist("scene")
        if len(scenes) != 1 or not isinstance(scenes[0], UploadFile):
            raise ProblemError(
                422,
                "Invalid request",
                "exactly one file part 'scene' is required",
                errors=[{"loc": ["scene"], "msg": "one file required"}],
            )
        scene_file = scenes[0]
        scene_bytes = await scene_file.read()
        filename = _safe_name(scene_file.filename) or "scene"
        assets: dict[str, bytes] = {}
        for index, part in enumerate(form.getlist("assets")):
            if not isinstance(part, UploadFile) or not part.filename:
                raise ProblemError(
                    422,
                    "Invalid request",
                    "each 'assets' part must be a file with a file name",
                    errors=[{"loc": ["assets", index], "msg": "not a named file"}],
                )
            name = part.filename
            if name in assets:
                raise ProblemError(
                    422,
                    "Invalid request",
                    f"two assets are named {name!r}",
                    errors=[{"loc": ["assets", index], "msg": "duplicate name"}],
                )
            assets[name] = await part.read()
        raw_settings: Any = None
        settings_parts = form.getlist("settings")
        if len(settings_parts) > 1:
            raise ProblemError(
                422,
                "Invalid settings",
                "give one 'settings' part",
                errors=[{"loc": ["settings"], "msg": "given more than once"}],
            )
        if settings_parts:
            part = settings_parts[0]
            text = await part.read() if isinstance(part, UploadFile) else part
            if text.strip() if isinstance(text, str) else text.strip():
                raw_settings = _loads(text, ["settings"], max_depth)
        settings = validate_settings(
            inline_image_assets(raw_settings, assets), limits, for_job=for_job
        )
        extras: dict[str, Any] = {}
        for name in extra:
            values = form.getlist(name)
            if len(values) > 1:
                raise ProblemError(
                    422,
                    "Invalid request",
                    f"give one {name!r} part",
                    errors=[{"loc": [name], "msg": "given more than once"}],
                )
            if values:
                value = values[0]
                extras[name] = (
                    (await value.read()).decode("utf-8", "replace")
                    if isinstance(value, UploadFile)
                    else value
                )
    finally:
        await form.close()
    if not scene_bytes:
        raise ProblemError(
            422,
            "Invalid scene",
            "the scene file is empty",
            errors=[{"loc": ["scene"], "msg": "empty file"}],
        )
    loc = ["body", "scene"]
    await _off_loop(len(scene_bytes), check_scene_file_depth, scene_bytes, loc, max_depth)
    digest = ""
    if for_job:
        parts = [b"multipart", filename.encode(), scene_bytes, settings.model_dump_json().encode()]
        for name, data in sorted(assets.items()):
            parts += [name.encode(), data]
        digest = _digest(*parts)
    return ParsedRender(
        settings=settings,
        source="file",
        scene_bytes=scene_bytes,
        filename=filename,
        assets=assets,
        digest=digest,
        extra=extras,
    )
