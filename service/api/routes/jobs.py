"""Jobs: ``POST /v1/jobs`` queues a render; status, outputs, cancel and delete by id."""

from __future__ import annotations

import re

from fastapi import APIRouter, Header, Request
from fastapi.responses import FileResponse, JSONResponse, Response

from renderer.settings import OUTPUT_NAMES
from service.api.deps import parse_render_request, state
from service.api.openapi import problem_responses, query_parameters, render_request_body
from service.api.schemas import Job as JobSchema
from service.core.problems import ProblemError
from service.core.store import FINISHED, Job

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

_JOB_ID = re.compile(r"^[0-9a-f]{32}$")
_IDEMPOTENCY_KEY = re.compile(r"^[\x21-\x7e]{1,255}$")


def _job_or_404(request: Request, job_id: str) -> Job:
    job = state(request).store.get(job_id) if _JOB_ID.match(job_id) else None
    if job is None:
        raise ProblemError(
            404,
            "Job not found",
            f"no job {job_id!r}",
            errors=[{"loc": ["path", "job_id"], "msg": "unknown job"}],
        )
    return job


def _public(request: Request, job: Job) -> dict:
    return job.public(state(request).live_progress(job.id))


@router.post(
    "",
    status_code=202,
    summary="Queue a render job",
    description=(
        "The same three request forms as `POST /v1/render`; `settings.outputs` lists the files"
        " to make (default `color.png`, `depth.exr`). Answers `202` with `Location`."
        " An `Idempotency-Key` header makes retries safe: the same key and body return the"
        " first job (`200`); the same key with another body is a `422`."
    ),
    openapi_extra={"requestBody": render_request_body(jobs=True), "parameters": query_parameters()},
    responses={
        200: {
            "description": "the job created earlier with this Idempotency-Key",
            "model": JobSchema,
        },
        202: {
            "description": "queued",
            "model": JobSchema,
            "headers": {"Location": {"schema": {"type": "string"}}},
        },
        **problem_responses(400, 401, 408, 413, 415, 422, 429, 503),
    },
    response_model=None,
)
async def create_job(
    request: Request,
    idempotency_key: str | None = Header(
        None, alias="Idempotency-Key", description="client-chosen key, 1-255 visible ASCII"
    ),
) -> JSONResponse:
    runtime = state(request)
    if idempotency_key is not None and not _IDEMPOTENCY_KEY.match(idempotency_key):
        raise ProblemError(
            400,
            "Bad request",
            "Idempotency-Key must be 1-255 visible ASCII characters",
            errors=[{"loc": ["header", "Idempotency-Key"], "msg": "invalid"}],
        )
    parsed = await parse_render_request(request, for_job=True)
    if idempotency_key is not None:
        existing = runtime.store.by_idempotency_key(idempotency_key)
        if existing is not None:
            return _replay(request, existing, parsed.digest)
    if runtime.store.count("queued") >= max(runtime.settings.queue_length, 1):
        runtime.metrics.rejected.inc()
        raise runtime.queue_full()
    job, created = runtime.store.create(
        settings=parsed.settings.model_dump(mode="json"),
        requested_outputs=list(dict.fromkeys(parsed.settings.outputs)),
        source=parsed.source,
        filename=parsed.filename,
        document=parsed.document_bytes,
        scene_bytes=parsed.scene_bytes,
        assets=parsed.assets,
        idempotency_key=idempotency_key,
        request_hash=parsed.digest,
    )
    if not created:
        return _replay(request, job, parsed.digest)
    runtime.wake()
    location = f"/v1/jobs/{job.id}"
    return JSONResponse(_public(request, job), status_code=202, headers={"Location": location})


def _replay(request: Request, job: Job, digest: str) -> JSONResponse:
    if job.request_hash != digest:
        raise ProblemError(
            422,
            "Idempotency-Key reused",
            "this Idempotency-Key was used for a different request",
            errors=[{"loc": ["header", "Idempotency-Key"], "msg": "reused with another body"}],
        )
    return JSONResponse(
        _public(request, job), status_code=200, headers={"Location": f"/v1/jobs/{job.id}"}
    )


@router.get(
    "/{job_id}",
    summary="A job: status, progress, timings, error, output links",
    response_model=JobSchema,
    responses=problem_responses(401, 404),
)
async def get_job(request: Request, job_id: str) -> JSONResponse:
    return JSONResponse(_public(request, _job_or_404(request, job_id)))


@router.get(
    "/{job_id}/outputs/{name}",
    summary="One output file of a finished job",
    response_class=Response,
    responses={
        200: {
            "description": "the file",
            "content": {
                t: {"schema": {"type": "string", "format": "binary"}}
                for t in ("image/png", "image/x-exr")
            },
        },
        **problem_responses(401, 404, 409),
    },
)
async def get_output(request: Request, job_id: str, name: str) -> Response:
    job = _job_or_404(request, job_id)
    if name not in OUTPUT_NAMES:
        raise ProblemError(
            404,
            "Output not found",
            f"{name!r} is not an output name ({', '.join(OUTPUT_NAMES)})",
            errors=[{"loc": ["path", "name"], "msg": "unknown output"}],
        )
    if job.status != "succeeded":
        raise ProblemError(
            409,
            "Job not finished",
            f"the job is {job.status}; outputs exist once it succeeded",
            errors=[{"loc": ["path", "job_id"], "msg": f"status {job.status}"}],
        )
    if name not in job.outputs:
        raise ProblemError(
            404,
            "Output not found",
            f"the job did not make {name!r} (made: {job.outputs})",
            errors=[{"loc": ["path", "name"], "msg": "not requested"}],
        )
    path = state(request).store.output_path(job.id, name)
    media = "image/png" if name.endswith(".png") else "image/x-exr"
    return FileResponse(path, media_type=media, filename=name, content_disposition_type="inline")


@router.post(
    "/{job_id}/cancel",
    summary="Cancel a queued or running job (best effort)",
    response_model=JobSchema,
    responses=problem_responses(401, 404, 409),
)
async def cancel_job(request: Request, job_id: str) -> JSONResponse:
    runtime = state(request)
    job = _job_or_404(request, job_id)
    if job.status in FINISHED:
        if job.status == "cancelled":
            return JSONResponse(_public(request, job))
        raise ProblemError(
            409,
            "Job finished",
            f"the job already {job.status}",
            errors=[{"loc": ["path", "job_id"], "msg": f"status {job.status}"}],
        )
    runtime.cancel_running(job.id)
    runtime.store.finish(job.id, "cancelled")
    return JSONResponse(_public(request, runtime.store.get(job.id) or job))


@router.delete(
    "/{job_id}",
    status_code=204,
    summary="Forget a job and its outputs",
    response_class=Response,
    responses=problem_responses(401, 404),
)
async def delete_job(request: Request, job_id: str) -> Response:
    runtime = state(request)
    job = _job_or_404(request, job_id)
    runtime.cancel_running(job.id)
    runtime.store.delete(job.id)
    return Response(status_code=204)
