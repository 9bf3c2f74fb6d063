"""``POST /v1/render``: render now, answer with the image itself."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from service.api.deps import parse_render_request, state
from service.api.openapi import problem_responses, query_parameters, render_request_body
from service.core.problems import ProblemError
from service.workers.tasks import RenderTask

router = APIRouter(tags=["render"])

IMAGE_CONTENT = {
    "image/png": {"schema": {"type": "string", "format": "binary"}},
    "image/x-exr": {"schema": {"type": "string", "format": "binary"}},
}

RENDER_HEADERS = {
    "X-Render-Time-Ms": {
        "description": "time the worker spent rendering (ms)",
        "schema": {"type": "number"},
    },
    "X-Triangles": {"description": "triangles in the scene", "schema": {"type": "integer"}},
    "X-Pixels": {"description": "width × height", "schema": {"type": "integer"}},
    "Server-Timing": {
        "description": "load, render, encode durations",
        "schema": {"type": "string"},
    },
}


def render_headers(result: dict) -> dict[str, str]:
    """Response headers describing a finished render."""
    timings = result.get("timings_ms") or {}
    stats = result.get("stats") or {}
    headers = {
        "X-Render-Time-Ms": f"{timings.get('render', 0.0):.3f}",
        "X-Triangles": str(stats.get("triangles", 0)),
        "X-Pixels": str(stats.get("pixels", 0)),
        "Server-Timing": ", ".join(f"{k};dur={v}" for k, v in timings.items()),
    }
    if stats.get("warnings"):
        headers["X-Render-Warnings"] = (
            "; ".join(stats["warnings"])[:2000].encode("ascii", "replace").decode()
        )
    return headers


@router.post(
    "/v1/render",
    summary="Render now; the response body is the image",
    description=(
        'Send the scene as JSON (`{"scene", "settings"}`), as a multipart upload (`scene`,'
        " `assets`, `settings` parts) or as a raw `model/gltf-binary` body with the scalar"
        " settings in the query string. `settings.format` picks the body: `png`, `exr`,"
        " `depth_png` or `depth_exr`."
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
    runtime = state(request)
    if not runtime.pool.ready:
        raise ProblemError(
            503, "Unavailable", "the worker pool is starting", headers={"Retry-After": "1"}
        )
    parsed = await parse_render_request(request)
    task = RenderTask(
        settings=parsed.settings.model_dump(mode="json"),
        document=parsed.document,
        scene_bytes=parsed.scene_bytes,
        filename=parsed.filename,
        assets=parsed.assets,
        time_limit_s=runtime.settings.render_seconds,
        limits=runtime.settings.limits,
        threads=runtime.settings.kernel_threads,
    )
    result = await runtime.render_now(task, "render", request.is_disconnected)
    if not result.get("ok"):
        raise ProblemError.from_dict(result["problem"])
    extension = {"image/png": "png", "image/x-exr": "exr"}.get(result["media_type"], "bin")
    headers = render_headers(result)
    headers["Content-Disposition"] = f'inline; filename="render.{extension}"'
    return Response(result["body"], media_type=result["media_type"], headers=headers)
