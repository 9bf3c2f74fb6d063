"""Liveness, readiness and Prometheus metrics (open even when API keys are configured;
``/metrics`` wants ``RENDER_METRICS_KEY`` when that is set)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.api.deps import require_metrics_key, state
from service.api.openapi import problem_responses
from service.api.schemas import Health, Ready

router = APIRouter(tags=["operations"])


@router.get("/healthz", summary="200 while the process serves", response_model=Health)
async def healthz() -> dict:
    return {"status": "ok"}


@router.get(
    "/readyz",
    summary="200 when the worker pool can take work, else 503",
    response_model=Ready,
    responses={503: {"description": "not ready", "model": Ready}},
)
async def readyz(request: Request) -> JSONResponse:
    runtime = state(request)
    pool = runtime.pool
    ready = pool.ready and not getattr(pool.executor, "broken", False)
    body = {
        "status": "ready" if ready else ("starting" if not pool.ready else "unavailable"),
        "workers": pool.workers,
        "in_flight": pool.in_flight,
        "queued_jobs": await runtime.db(runtime.store.count, "queued"),
    }
    headers = {} if ready else {"Retry-After": "1"}
    return JSONResponse(body, status_code=200 if ready else 503, headers=headers)


@router.get(
    "/metrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={
        200: {
            "content": {"text/plain": {"schema": {"type": "string"}}},
            "description": "Prometheus text format",
        },
        **problem_responses(401),
    },
    dependencies=[Depends(require_metrics_key)],
)
async def metrics(request: Request) -> Response:
    runtime = state(request)
    await runtime.update_gauges()
    return Response(generate_latest(runtime.metrics.registry), media_type=CONTENT_TYPE_LATEST)
