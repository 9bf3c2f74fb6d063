"""Jobs: ``POST /v1/jobs`` queues a render; the caller's jobs listed (``GET /v1/jobs``);
status, outputs, cancel and delete by id.

With API keys configured a job belongs to the key that made it: any other key gets the same
404 as for an unknown id (the id's existence is not confirmed); admin keys see every job.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
import re
from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse

from renderer.batch import batch_pixels, frame_count
from renderer.settings import OUTPUT_NAMES
from service.api.deps import parse_render_request, principal, state
from service.api.openapi import problem_responses, query_parameters, render_request_body
from service.api.schemas import JobList
from service.core.keys import Principal
from service.core.problems import ProblemError
from service.core.store import FINISHED, Job, JobStatus, is_disk_full
from service.core.zipstream import zip_stream

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

_JOB_ID = re.compile(r"^[0-9a-f]{32}$")
_IDEMPOTENCY_KEY = re.compile(r"^[\x21-\x7e]{1,255}$")


DEFAULT_PAGE_SIZE = 50
MAX_PAGE_SIZE = 1000


def _may_see(who: Principal | None, job: Job) -> bool:
    """No keys configured, an admin key, or the key that made the job."""
    return who is None or who.admin or hmac.compare_digest(job.owner, who.owner)


async def _job_or_404(request: Request, job_id: str) -> Job:
    runtime = state(request)
    job = await runtime.db(runtime.store.get, job_id) if _JOB_ID.match(job_id) else None
    if job is None or not _may_see(principal(request), job):
        raise ProblemError(
            404,
            "Not found",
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
    openapi_extra={
        "requestBody": render_request_body(jobs=True),
        "parameters": query_parameters(jobs=True),
    },
    responses={
        200: {
            "description": "the job created earlier with this Idempotency-Key",
            "model": Job,
        },
        202: {
            "description": "queued",
            "model": Job,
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
    who = principal(request)
    owner = who.owner if who else ""
    if idempotency_key is not None:  # idempotency keys are scoped per API key
        existing = await runtime.db(runtime.store.by_idempotency_key, idempotency_key, owner)
        if existing is not None:
            return _replay(request, existing, parsed.digest)
    if await runtime.db(runtime.store.count, "queued") >= max(runtime.settings.queue_length, 1):
        runtime.metrics.rejected.inc()
        raise runtime.queue_full()
    if who is not None:
        runtime.quotas.check_queued(who, await runtime.db(runtime.store.count, "queued", owner))
        runtime.quotas.take_pixels(who, batch_pixels(parsed.settings))  # every frame's
    try:
        job, created = await _create(runtime, parsed, idempotency_key, owner, who)
    except Exception as exc:
        if not is_disk_full(exc):
            raise
        raise runtime.disk_full(exc, "request") from None
    if not created:
        return _replay(request, job, parsed.digest)
    runtime.wake()
    location = f"/v1/jobs/{job.id}"
    return JSONResponse(_public(request, job), status_code=202, headers={"Location": location})


async def _create(runtime, parsed, idempotency_key: str | None, owner: str, who) -> tuple:
    return await runtime.db(
        runtime.store.create,
        # as given: a field left unset stays unset for the worker (a glTF camera's znear)
        settings=parsed.settings.model_dump(mode="json", exclude_unset=True),
        frames_total=frame_count(parsed.settings),
        requested_outputs=list(dict.fromkeys(parsed.settings.outputs)),
        source=parsed.source,
        filename=parsed.filename,
        document=parsed.document_bytes,
        scene_bytes=parsed.scene_bytes,
        assets=parsed.assets,
        idempotency_key=idempotency_key,
        request_hash=parsed.digest,
        owner=owner,
        owner_name=who.name if who else "",
    )


def _replay(request: Request, job: Job, digest: str) -> JSONResponse:
    if job.request_hash != digest:
        raise ProblemError(
            422,
            "Idempotency-Key reused",
            "this Idempotency-Key was used for a different request",
            errors=[{"loc": ["header", "Idempotency-Key"], "msg": "reused with another body"}],
            slug="idempotency-key-reused",
        )
    return JSONResponse(
        _public(request, job), status_code=200, headers={"Location": f"/v1/jobs/{job.id}"}
    )


def _timestamp(value: datetime | None) -> float | None:
    if value is None:
        return None
    if value.tzinfo is None:  # RFC 3339 without an offset: UTC
        value = value.replace(tzinfo=UTC)
    return value.timestamp()


def _fingerprint(statuses: list[str], after: float | None, before: float | None) -> str:
    text = json.dumps([sorted(set(statuses)), after, before])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _encode_token(job: Job, fingerprint: str) -> str:
    raw = json.dumps({"t": job.created_at, "i": job.id, "f": fingerprint}).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def _bad_token(detail: str) -> ProblemError:
    return ProblemError(
        400,
        "Bad request",
        detail,
        errors=[{"loc": ["query", "page_token"], "msg": detail}],
    )


def _decode_token(token: str, fingerprint: str) -> tuple[float, str]:
    try:
        raw = base64.urlsafe_b64decode(token + "=" * (-len(token) % 4))
        cursor = json.loads(raw)
        after = (float(cursor["t"]), str(cursor["i"]))
        given = str(cursor["f"])
    except (binascii.Error, ValueError, TypeError, KeyError):
        raise _bad_token("page_token is not a token this service gave out") from None
    if not _JOB_ID.match(after[1]):
        raise _bad_token("page_token is not a token this service gave out")
    if given != fingerprint:
        raise _bad_token("page_token belongs to a listing with other filters")
    return after


@router.get(
    "",
    summary="The caller's jobs, newest first, a page at a time",
    description=(
        "Jobs of the calling API key (every job for an admin key, or when no keys are"
        " configured), newest first (`created_at`, then `id`, descending). Pagination follows"
        " AIP-158: `page_size` (default 50, at most 1000; 0 = the default), `page_token` from"
        " the previous page's `next_page_token` (empty on the last page) with the same"
        " filters. The token is a cursor on (`created_at`, `id`), so jobs created while"
        " paging never shift a page: no job is repeated or skipped. Filters: `status`"
        " (repeatable: any of them) and `created_after` / `created_before` (RFC 3339, exclusive)."
    ),
    response_model=JobList,
    responses=problem_responses(400, 401, 422, 429),
)
async def list_jobs(
    request: Request,
    page_size: Annotated[int, Query(ge=0, le=2**31 - 1, description="jobs per page")] = 0,
    page_token: Annotated[
        str, Query(max_length=512, description="next_page_token of the previous page")
    ] = "",
    status: Annotated[list[JobStatus], Query(description="only jobs in these statuses")] = [],  # noqa: B006
    created_after: Annotated[
        datetime | None, Query(description="only jobs created after (RFC 3339)")
    ] = None,
    created_before: Annotated[
        datetime | None, Query(description="only jobs created before (RFC 3339)")
    ] = None,
) -> JSONResponse:
    runtime = state(request)
    who = principal(request)
    size = min(page_size or DEFAULT_PAGE_SIZE, MAX_PAGE_SIZE)
    after_t, before_t = _timestamp(created_after), _timestamp(created_before)
    fingerprint = _fingerprint(list(status), after_t, before_t)
    cursor = _decode_token(page_token, fingerprint) if page_token else None
    jobs = await runtime.db(
        runtime.store.list_jobs,
        owner=None if who is None or who.admin else who.owner,
        statuses=sorted(set(status)),
        created_after=after_t,
        created_before=before_t,
        after=cursor,
        limit=size + 1,
    )
    page, more = jobs[:size], len(jobs) > size
    return JSONResponse(
        {
            "jobs": [_public(request, job) for job in page],
            "next_page_token": _encode_token(page[-1], fingerprint) if more else "",
        }
    )


@router.get(
    "/{job_id}",
    summary="A job: status, progress, timings, error, output links",
    response_model=Job,
    responses=problem_responses(401, 404),
)
async def get_job(request: Request, job_id: str) -> JSONResponse:
    return JSONResponse(_public(request, await _job_or_404(request, job_id)))


_OUTPUT_NAME = re.compile(r"^(frames/\d{4,}/)?(?P<output>[a-z]+\.[a-z]+)$")
ZIP_NAME = "outputs.zip"


def _require_succeeded(job: Job) -> None:
    if job.status != "succeeded":
        raise ProblemError(
            409,
            "Conflict",
            f"the job is {job.status}; outputs exist once it succeeded",
            errors=[{"loc": ["path", "job_id"], "msg": f"status {job.status}"}],
        )


@router.get(
    "/{job_id}/outputs/{name:path}",
    summary="One output file of a finished job",
    description=(
        "`name` is one of the job's `outputs`: an output name (`color.png`), or a batch"
        " frame's (`frames/0003/color.png`)."
    ),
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
    job = await _job_or_404(request, job_id)
    match = _OUTPUT_NAME.match(name)
    if match is None or match["output"] not in OUTPUT_NAMES:
        raise ProblemError(
            404,
            "Not found",
            f"{name!r} is not an output name ({', '.join(OUTPUT_NAMES)}, or a batch frame's"
            " frames/NNNN/<name>)",
            errors=[{"loc": ["path", "name"], "msg": "unknown output"}],
        )
    _require_succeeded(job)
    if name not in job.output_names:
        made = job.output_names if len(job.output_names) <= 8 else job.output_names[:8] + ["…"]
        raise ProblemError(
            404,
            "Not found",
            f"the job did not make {name!r} (made: {made})",
            errors=[{"loc": ["path", "name"], "msg": "not requested"}],
        )
    path = state(request).store.output_path(job.id, name)
    media = "image/png" if name.endswith(".png") else "image/x-exr"
    filename = name.replace("/", "-")
    return FileResponse(
        path, media_type=media, filename=filename, content_disposition_type="inline"
    )


@router.get(
    f"/{{job_id}}/{ZIP_NAME}",
    summary="Every output of a finished job in one zip",
    description=(
        "A zip (stored, not compressed: PNG and EXR are compressed already) of the job's"
        " `outputs`, each under its output name (`color.png`, `frames/0000/color.png`, …),"
        " streamed as it is written."
    ),
    response_class=Response,
    responses={
        200: {
            "description": "the zip",
            "content": {"application/zip": {"schema": {"type": "string", "format": "binary"}}},
        },
        **problem_responses(401, 404, 409),
    },
)
async def get_outputs_zip(request: Request, job_id: str) -> StreamingResponse:
    job = await _job_or_404(request, job_id)
    _require_succeeded(job)
    store = state(request).store
    files = [(name, store.output_path(job.id, name)) for name in job.output_names]
    return StreamingResponse(
        zip_stream(files),
        media_type="application/zip",
        headers={"Content-Disposition": f'attachment; filename="{job.id}-{ZIP_NAME}"'},
    )


@router.post(
    "/{job_id}/cancel",
    summary="Cancel a queued or running job (best effort)",
    response_model=Job,
    responses=problem_responses(401, 404, 409),
)
async def cancel_job(request: Request, job_id: str) -> JSONResponse:
    runtime = state(request)
    job = await _job_or_404(request, job_id)
    if job.status in FINISHED:
        if job.status == "cancelled":
            return JSONResponse(_public(request, job))
        raise ProblemError(
            409,
            "Conflict",
            f"the job already {job.status}",
            errors=[{"loc": ["path", "job_id"], "msg": f"status {job.status}"}],
        )
    runtime.cancel_running(job.id)
    await runtime.db(runtime.store.finish, job.id, "cancelled")
    return JSONResponse(_public(request, await runtime.db(runtime.store.get, job.id) or job))


@router.delete(
    "/{job_id}",
    status_code=204,
    summary="Forget a job and its outputs",
    response_class=Response,
    responses=problem_responses(401, 404),
)
async def delete_job(request: Request, job_id: str) -> Response:
    runtime = state(request)
    job = await _job_or_404(request, job_id)
    runtime.cancel_running(job.id)
    await runtime.db(runtime.store.delete, job.id)
    return Response(status_code=204)
