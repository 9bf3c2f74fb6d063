"""``POST /v1/render``: render now, answer with the image itself."""

from __future__ import annotations

import secrets
import time

from fastapi import APIRouter, Request
from fastapi.responses import Response

from service.api.deps import parse_render_request, principal, state
from service.api.openapi import problem_responses, query_parameters, render_request_body
from service.core.problems import ProblemError
from service.workers.tasks import RenderTask, TaskResult

router = APIRouter(tags=["render"])

IMAGE_CONTENT = {
    "image/png": {"schema": {"type": "string", "format": "binary"}},
    "image/x-exr": {"schema": {"type": "string", "format": "binary"}},
    "multipart/mixed": {"schema": {"type": "string", "format": "binary"}},
}

RENDER_HEADERS = {
    "X-Render-Time-Ms": {
        "description": "time the worker spent rendering (ms)",
        "schema": {"type": "number"},
    },
    "X-Triangles": {"description": "triangles in the scene", "schema": {"type": "integer"}},
    "X-Pixels": {"description": "width × height", "schema": {"type": "integer"}},
    "X-Render-Tiles": {
        "description": "tiles of rows the frame was split into across the workers "
        "(RENDER_TILE_SPLIT_PIXELS); 1 = rendered whole",
        "schema": {"type": "integer"},
    },
    "Server-Timing": {
        "description": "durations in ms: parse (reading and validating the request), pool (the"
        " wait for a worker and the hand-over to its process and back), then the worker's load,"
        ' render and encode (load has desc="cached" when the worker had loaded the same scene'
        " file before)",
        "schema": {"type": "string"},
    },
}


def render_headers(
    result: TaskResult, service_ms: dict[str, float] | None = None
) -> dict[str, str]:
    """Response headers describing a finished render; ``service_ms``: the API process's own
    stages (``parse``, ``pool``), listed first in ``Server-Timing``."""
    timings = {**(service_ms or {}), **result.timings_ms}
    stats = result.stats
    headers = {
        "X-Render-Time-Ms": f"{timings.get('render', 0.0):.3f}",
        "X-Triangles": str(stats.get("triangles", 0)),
        "X-Pixels": str(stats.get("pixels", 0)),
        "X-Render-Tiles": str(stats.get("tiles", 1)),
        "Server-Timing": ", ".join(
            f"{k};dur={v}" + (';desc="cached"' if k == "load" and stats.get("scene_cached") else "")
            for k, v in timings.items()
        ),
    }
    if stats.get("warnings"):
        headers["X-Render-Warnings"] = (
            "; ".join(stats["warnings"])[:2000].encode("ascii", "replace").decode()
        )
    return headers


def requested_outputs(settings) -> list[str]:  # noqa: ANN001
    """The outputs a request named explicitly (``settings.outputs`` or ``?outputs=``), once
    each; [] when it named none (then ``settings.format`` picks the one body)."""
    if "outputs" not in settings.model_fields_set:
        return []
    return list(dict.fromkeys(settings.outputs))


def multipart_mixed(parts: list[tuple[str, str, bytes]]) -> tuple[bytes, str]:
    """A ``multipart/mixed`` body (RFC 2046) of named files, and its Content-Type."""
    boundary = "render-" + secrets.token_hex(16)
    chunks = []
    for name, media, data in parts:
        chunks.append(
            f"--{boundary}\r\nContent-Type: {media}\r\n"
            f'Content-Disposition: attachment; name="{name}"; filename="{name}"\r\n'
            f"Content-Length: {len(data)}\r\n\r\n".encode()
        )
        chunks.append(data)
        chunks.append(b"\r\n")
    chunks.append(f"--{boundary}--\r\n".encode())
    return b"".join(chunks), f'multipart/mixed; boundary="{boundary}"'


@router.post(
    "/v1/render",
    summary="Render now; the response body is the image",
    description=(
        'Send the scene as JSON (`{"scene", "settings"}`), as a multipart upload (`scene`,'
        " `assets`, `settings` parts) or as a raw `model/gltf-binary` body with the scalar"
        " settings in the query string (the query parameters apply only to that raw-body"
        " form). `settings.format` picks the body: `png`, `exr`, `depth_png` or `depth_exr`."
        " With `settings.outputs` given, exactly those files come back: one output is the"
        " body itself, several are a `multipart/mixed` body with a part per output in the"
        ' order asked, each named (`Content-Disposition: attachment; name="depth.exr"`).'
    ),
    openapi_extra={
        "requestBody": render_request_body(jobs=False),
        "parameters": query_parameters(),
    },
    responses={
        200: {"description": "the image", "content": IMAGE_CONTENT, "headers": RENDER_HEADERS},
        **problem_responses(400, 401, 408, 413, 415, 422, 429, 500, 503, 504),
    },
    response_class=Response,
)
async def render_now(request: Request) -> Response:
    received = time.perf_counter()
    runtime = state(request)
    if not runtime.pool.ready:
        raise ProblemError(
            503, "Unavailable", "the worker pool is starting", headers={"Retry-After": "1"}
        )
    parsed = await parse_render_request(request)
    parsed_at = time.perf_counter()
    outputs = requested_outputs(parsed.settings)
    task = RenderTask(
        outputs=outputs,
        settings=parsed.settings,
        document=parsed.document,
        scene_bytes=parsed.scene_bytes,
        filename=parsed.filename,
        assets=parsed.assets,
        time_limit_s=runtime.settings.render_seconds,
        limits=runtime.settings.limits,
        threads=runtime.settings.kernel_threads,
    )
    result = await runtime.render_now(
        task,
        "render",
        request.is_disconnected,
        who=principal(request),
        pixels=parsed.settings.width * parsed.settings.height,
    )
    if not result.ok:
        raise result.error()
    worker_ms = sum(result.timings_ms.values())
    pool_ms = (time.perf_counter() - parsed_at) * 1000.0 - worker_ms
    headers = render_headers(
        result,
        {"parse": round((parsed_at - received) * 1000.0, 3), "pool": round(max(0.0, pool_ms), 3)},
    )
    if outputs:
        parts = result.parts
        if len(parts) == 1:
            name, media, body = parts[0]
            headers["Content-Disposition"] = f'inline; filename="{name}"'
            return Response(body, media_type=media, headers=headers)
        body, content_type = multipart_mixed(parts)
        return Response(body, media_type=content_type, headers=headers)
    extension = {"image/png": "png", "image/x-exr": "exr"}.get(result.media_type, "bin")
    headers["Content-Disposition"] = f'inline; filename="render.{extension}"'
    return Response(result.body, media_type=result.media_type, headers=headers)
