"""``POST /v1/compare``: one scene, several settings variants, one labelled contact sheet."""

from __future__ import annotations

import asyncio
import io
import re
from typing import Any

import numpy as np
from fastapi import APIRouter, Request
from fastapi.responses import Response

from renderer.compare import contact_sheet, resolve_variants, variant_settings
from renderer.errors import RenderInputError
from renderer.outputs import encode_png
from service.api.deps import _loads, parse_render_request, principal, state
from service.api.openapi import compare_request_body, problem_responses, query_parameters
from service.core.problems import ProblemError, problem_from_input_error
from service.workers.tasks import RenderTask, TaskResult

router = APIRouter(tags=["render"])

COMPARE_MEMBERS = ("variants", "preset", "columns")
"""What a compare request has besides ``scene`` and ``settings`` (JSON keys, multipart
text parts, or query parameters with a raw model/gltf-* body)."""

_DIGITS = re.compile(r"^\d{1,4}$")


def _invalid(loc: str, msg: str) -> ProblemError:
    return ProblemError(422, "", f"{loc}: {msg}", errors=[{"loc": [loc], "msg": msg}])


def _members(extra: dict[str, Any], max_depth: int, text_form: bool) -> tuple[Any, Any, int | None]:
    """``variants``, ``preset`` and ``columns`` (an integer ≥ 1) of a request; in the
    ``text_form``s (a multipart part, the query string) ``variants`` is JSON text and
    ``columns`` digits."""
    variants = extra.get("variants")
    columns = extra.get("columns")
    if text_form:
        if variants is not None:
            variants = _loads(variants, ["variants"], max_depth)
        if isinstance(columns, str) and _DIGITS.match(columns):
            columns = int(columns)
    if columns is not None and (
        isinstance(columns, bool) or not isinstance(columns, int) or columns < 1
    ):
        raise _invalid("columns", "must be an integer of at least 1")
    return variants, extra.get("preset"), columns


def _sheet(results: list[TaskResult], captions: list[str], columns: int | None) -> bytes:
    """The sheet PNG of the variants' colour PNGs (decoded back to their RGBA bytes)."""
    from PIL import Image

    images = []
    for result in results:
        _, _, png = result.parts[0]
        with Image.open(io.BytesIO(png)) as decoded:
            images.append(np.asarray(decoded.convert("RGBA")))
    return encode_png(contact_sheet(images, captions, columns))


@router.post(
    "/v1/compare",
    summary="Render one scene with several settings variants; the body is one contact sheet",
    description=(
        "The request forms of `POST /v1/render`, with `variants` (a list of partial settings,"
        " each merged over `settings`) or `preset` (the name of a setting:"
        " `shading`, `texture_filter`, `interpolation`, `visibility`, `reflectance`; one"
        " variant per allowed value), and optionally `columns`: JSON keys, multipart text parts"
        " (`variants` as JSON text), or query parameters with a raw `model/gltf-binary` body."
        " Each variant is a render of its own on the worker pool; the answer is one PNG: the"
        " colour images in rows of `columns` (default ⌈√n⌉), each byte for byte the image"
        " `POST /v1/render` gives for those settings, with its caption (the settings the"
        " variant sets) beneath. `format` and `outputs` are not taken (the sheet is a PNG)."
        ' Errors name the variant: `["variants", 2, "shading"]`.'
    ),
    openapi_extra={
        "requestBody": compare_request_body(),
        "parameters": query_parameters(compare=True),
    },
    responses={
        200: {
            "description": "the contact sheet",
            "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
            "headers": {
                "X-Variants": {"description": "cells on the sheet", "schema": {"type": "integer"}},
                "X-Render-Time-Ms": {
                    "description": "the workers' render time, all variants together (ms)",
                    "schema": {"type": "number"},
                },
            },
        },
        **problem_responses(400, 401, 408, 413, 415, 422, 429, 500, 503, 504),
    },
    response_class=Response,
)
async def compare(request: Request) -> Response:
    runtime = state(request)
    if not runtime.pool.ready:
        raise ProblemError(
            503, "Unavailable", "the worker pool is starting", headers={"Retry-After": "1"}
        )
    parsed = await parse_render_request(request, extra=COMPARE_MEMBERS)
    limits = runtime.settings.limits
    variants_raw, preset, columns = _members(
        parsed.extra, runtime.settings.max_json_depth, text_form=parsed.source == "file"
    )
    try:
        chosen = resolve_variants(variants_raw, preset, limits)
        variants = variant_settings(parsed.settings, chosen, limits)
    except RenderInputError as exc:
        raise problem_from_input_error(exc) from None
    who = principal(request)
    # at most one variant per worker at a time: a sheet spreads over every worker without
    # filling the queue that other requests wait in; a key with a running_jobs limit runs
    # only as many at once as it has room for (429 when it has none), and its pixels are
    # charged for the whole sheet before any render starts
    at_once = runtime.pool.workers
    if who is not None:
        busy = await runtime.db(runtime.store.count, "running", who.owner)
        room = runtime.quotas.running_room(who, busy)
        if room is not None:
            at_once = min(at_once, room)
        runtime.quotas.take_pixels(who, sum(v.settings.width * v.settings.height for v in variants))
    running = asyncio.Semaphore(max(1, at_once))

    # the first failure stops the variants not yet started; those running finish (a
    # cancelled await would leave its worker busy after the slot is released), each still
    # cancelled by its own poll when the client hangs up
    failures: list[tuple[int, ProblemError]] = []

    async def one(index: int, settings: Any) -> TaskResult | None:
        task = RenderTask(
            outputs=["color.png"],
            settings=settings,
            document=parsed.document,
            scene_bytes=parsed.scene_bytes,
            filename=parsed.filename,
            assets=parsed.assets,
            time_limit_s=runtime.settings.render_seconds,
            limits=limits,
            threads=runtime.settings.kernel_threads,
        )
        async with running:
            if failures:
                return None
            try:
                result = await runtime.render_now(
                    task,
                    "compare",
                    request.is_disconnected,
                    who=who,
                    pixels=0,  # taken above, for the whole sheet
                )
            except ProblemError as exc:
                failures.append((index, exc))
                return None
        if not result.ok:
            failures.append((index, result.error()))
            return None
        return result

    done = await asyncio.gather(*(one(i, v.settings) for i, v in enumerate(variants)))
    if failures:
        raise min(failures, key=lambda failure: failure[0])[1]
    results = [r for r in done if r is not None]
    body = await asyncio.to_thread(_sheet, results, [v.caption for v in variants], columns)
    render_ms = sum(r.timings_ms.get("render", 0.0) for r in results)
    headers = {
        "X-Variants": str(len(variants)),
        "X-Render-Time-Ms": f"{render_ms:.3f}",
        "Content-Disposition": 'inline; filename="compare.png"',
    }
    return Response(body, media_type="image/png", headers=headers)
