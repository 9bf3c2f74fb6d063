"""``POST /render``: Drake's glTF render-server protocol (``RenderEngineGltfClient``).

One multipart form per image: the glTF scene file and the camera's intrinsics. The camera's
pose comes from the glTF's camera 0 (``"Camera Node"``), its projection from the form's
``focal_x, focal_y, center_x, center_y, near, far``. Replies: colour as an RGBA PNG, depth as a
single-channel float32 TIFF in metres (0 below ``min_depth``, +inf beyond ``max_depth`` or
where nothing was hit), labels as an RGB PNG of exact ``baseColorFactor`` colours on white.
Errors are ``text/plain`` under 8 KB, which the client shows in its exception.
"""

from __future__ import annotations

import hashlib
import math
import re

from fastapi import APIRouter, Request
from fastapi.responses import Response
from pydantic import ValidationError
from starlette.datastructures import UploadFile

from renderer.settings import CameraSettings, RenderSettings, check_limits
from service.api.deps import MULTIPART, media_type, read_body, state
from service.api.openapi import STATUS_TEXT
from service.core.problems import ProblemError, problem_from_validation
from service.workers.tasks import DrakeRequest, RenderTask

router = APIRouter(tags=["drake"])

FLOAT_FIELDS = ("near", "far", "focal_x", "focal_y", "fov_x", "fov_y", "center_x", "center_y")
DEPTH_FIELDS = ("min_depth", "max_depth")
INT_FIELDS = ("width", "height")
KNOWN_FIELDS = {
    "scene",
    "scene_sha256",
    "image_type",
    "submit",
    *FLOAT_FIELDS,
    *DEPTH_FIELDS,
    *INT_FIELDS,
}

_DIGITS = re.compile(r"^[0-9]{1,9}$")

TEXT = {"text/plain": {"schema": {"type": "string", "maxLength": 8192}}}

DRAKE_FORM = {
    "type": "object",
    "required": [
        "scene",
        "image_type",
        "width",
        "height",
        "near",
        "far",
        "focal_x",
        "focal_y",
        "center_x",
        "center_y",
    ],
    "properties": {
        "scene": {"type": "string", "format": "binary", "description": "the glTF (JSON) file"},
        "scene_sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
        "image_type": {"type": "string", "enum": ["color", "depth", "label"]},
        "min_depth": {"type": "number"},
        "max_depth": {"type": "number"},
        "width": {"type": "integer", "minimum": 1},
        "height": {"type": "integer", "minimum": 1},
        "near": {"type": "number", "exclusiveMinimum": 0},
        "far": {"type": "number", "exclusiveMinimum": 0},
        "focal_x": {"type": "number", "exclusiveMinimum": 0},
        "focal_y": {"type": "number", "exclusiveMinimum": 0},
        "fov_x": {"type": "number"},
        "fov_y": {"type": "number"},
        "center_x": {"type": "number"},
        "center_y": {"type": "number"},
        "submit": {"type": "string"},
    },
}


def _bad(status: int, detail: str, field: str | None = None) -> ProblemError:
    errors = [{"loc": [field], "msg": detail}] if field else []
    title = {
        400: "Bad request",
        413: "Over a configured limit",
        415: "Unsupported media type",
        422: "Invalid input",
    }.get(status, "Error")
    return ProblemError(status, title, detail, errors=errors)


def _number(form, name: str, required: bool = True) -> float | None:
    value = form.get(name)
    if value is None or (isinstance(value, str) and not value.strip()):
        if required:
            raise _bad(422, f"form field {name!r} is required", name)
        return None
    if not isinstance(value, str):
        raise _bad(422, f"form field {name!r} must be a number, not a file", name)
    try:
        number = float(value)
    except ValueError:
        raise _bad(422, f"form field {name!r} is not a number: {value[:40]!r}", name) from None
    if not math.isfinite(number):
        raise _bad(422, f"form field {name!r} must be a finite number", name)
    return number


@router.post(
    "/render",
    summary="Drake's glTF render-server protocol",
    description=(
        "What `pydrake.geometry.RenderEngineGltfClient` posts: one form per image. Colour is an"
        " RGBA PNG, depth a float32 TIFF in metres (0 below `min_depth`, +inf beyond"
        " `max_depth`), labels an RGB PNG (`r | g << 8`, white = none). Errors are plain text."
    ),
    openapi_extra={
        "requestBody": {"required": True, "content": {MULTIPART: {"schema": DRAKE_FORM}}}
    },
    responses={
        200: {
            "description": "the image (PNG or TIFF)",
            "content": {
                "image/png": {"schema": {"type": "string", "format": "binary"}},
                "image/tiff": {"schema": {"type": "string", "format": "binary"}},
            },
        },
        **{
            code: {"description": STATUS_TEXT[code], "content": TEXT}
            for code in (400, 401, 408, 413, 415, 422, 429, 500, 503, 504)
        },
    },
    response_class=Response,
)
async def drake_render(request: Request) -> Response:
    runtime = state(request)
    if not runtime.pool.ready:
        raise ProblemError(
            503, "Unavailable", "the worker pool is starting", headers={"Retry-After": "1"}
        )
    if media_type(request) != MULTIPART:
        raise _bad(415, "POST /render takes multipart/form-data (Drake's glTF client form)")
    await read_body(request, runtime.settings.max_body_bytes)
    try:
        form = await request.form(max_files=2, max_fields=64, max_part_size=1 << 20)
    except Exception as exc:
        raise _bad(400, f"the multipart body could not be parsed: {exc}") from None
    try:
        unknown = sorted(set(form) - KNOWN_FIELDS)
        if unknown:
            raise _bad(422, f"unknown form fields {unknown}", unknown[0])
        scene = form.get("scene")
        if not isinstance(scene, UploadFile):
            raise _bad(422, "file part 'scene' (the glTF) is required", "scene")
        data = await scene.read()
        image_type = form.get("image_type")
        if image_type not in ("color", "depth", "label"):
            raise _bad(422, "image_type must be color, depth or label", "image_type")
        digest = form.get("scene_sha256")
        actual = hashlib.sha256(data).hexdigest()
        if isinstance(digest, str) and digest and digest.lower() != actual:
            raise _bad(400, "scene_sha256 does not match the uploaded scene", "scene_sha256")
        numbers = {
            name: _number(form, name)
            for name in ("near", "far", "focal_x", "focal_y", "center_x", "center_y")
        }
        sizes = {}
        for name in INT_FIELDS:
            value = form.get(name)
            if not isinstance(value, str) or not _DIGITS.match(value.strip()):
                raise _bad(422, f"form field {name!r} must be a positive integer", name)
            sizes[name] = int(value)
        min_depth = _number(form, "min_depth", required=image_type == "depth")
        max_depth = _number(form, "max_depth", required=image_type == "depth")
        filename = (scene.filename or "scene.gltf").rsplit("/", 1)[-1]
    finally:
        await form.close()
    if not data:
        raise _bad(422, "the scene file is empty", "scene")
    if (
        image_type == "depth"
        and min_depth is not None
        and max_depth is not None
        and not 0 <= min_depth <= max_depth
    ):
        raise _bad(422, "need 0 <= min_depth <= max_depth", "min_depth")
    try:
        camera = CameraSettings(
            gltf_camera=0,
            fx=numbers["focal_x"],
            fy=numbers["focal_y"],
            cx=numbers["center_x"],
            cy=numbers["center_y"],
            znear=numbers["near"],
            zfar=numbers["far"],
        )
        overrides: dict = {}
        if image_type == "label":
            overrides = {
                "shading": "unlit",
                "samples": 1,
                "background": [1.0, 1.0, 1.0, 1.0],
                "color_space": "linear",
                "texture_filter": "nearest",
            }
        elif image_type == "depth":
            overrides = {"shading": "unlit", "samples": 1}
        settings = RenderSettings(
            width=sizes["width"], height=sizes["height"], camera=camera, **overrides
        )
    except ValidationError as exc:
        raise problem_from_validation(exc) from None
    check_limits(settings, runtime.settings.limits)
    if not filename.lower().endswith((".gltf", ".glb")):
        filename = "scene.gltf"
    task = RenderTask(
        settings=settings.model_dump(mode="json"),
        scene_bytes=data,
        filename=filename,
        time_limit_s=runtime.settings.render_seconds,
        limits=runtime.settings.limits,
        threads=runtime.settings.kernel_threads,
        drake=DrakeRequest(image_type, min_depth, max_depth),
    )
    result = await runtime.render_now(task, "drake", request.is_disconnected)
    if not result.get("ok"):
        raise ProblemError.from_dict(result["problem"])
    return Response(result["body"], media_type=result["media_type"])
