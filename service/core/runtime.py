"""The service's runtime: the worker pool, the job store and the job dispatcher.

:class:`Runtime` is created by the app's lifespan and lives on ``app.state.runtime``. Jobs are
queued in the store (durable) and handed to the pool only when a worker is free, so a queued
job costs no memory and a cancel before it starts is immediate.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Awaitable, Callable
from typing import Any

from service.core.config import ServiceSettings
from service.core.logging import job_id_var
from service.core.metrics import Metrics
from service.core.problems import ProblemError
from service.core.store import Job, JobStore
from service.workers.pool import QueueFull, RenderPool, WorkerDied
from service.workers.tasks import RenderTask

log = logging.getLogger("service.runtime")


def worker_died_problem(exc: Exception) -> dict[str, Any]:
    return ProblemError(500, "Worker died", str(exc), slug="worker-died").body()


class Runtime:
    """Everything the routes share: settings, metrics, pool, store, dispatcher."""

    def __init__(self, settings: ServiceSettings):
        self.settings = settings
        self.metrics = Metrics()
        self.store = JobStore(settings.data_dir)
        self.pool = RenderPool(
            settings.workers,
            settings.queue_length,
            retries=settings.worker_retries,
            on_restart=self.metrics.worker_restarts.inc,
            kernel_threads=settings.kernel_threads,
        )
        self._wake = asyncio.Event()
        self._tasks: set[asyncio.Task] = set()
        self._running: dict[str, int] = {}  # job id -> pool slot
        self._background: list[asyncio.Task] = []
        self.started_at = time.time()

    async def start(self) -> None:
        requeued, failed = self.store.recover(max_attempts=1 + self.settings.worker_retries)
        if requeued or failed:
            log.warning(
                "recovered jobs left running by a stopped service",
                extra={"requeued": requeued, "failed": failed},
            )
        self.store.expire(self.settings.job_retention_seconds)
        await self.pool.start()
        self._background.append(asyncio.create_task(self._dispatch_loop()))
        self._background.append(asyncio.create_task(self._expire_loop()))
        self.wake()

    async def stop(self) -> None:
        for task in self._background:
            task.cancel()
        interrupted = dict(self._running)
        for task in list(self._tasks):
            task.cancel()
        with contextlib.suppress(Exception):
            await asyncio.gather(*self._background, *self._tasks, return_exceptions=True)
        for job_id, slot in interrupted.items():  # a clean stop re-queues, costing no attempt
            self.store.requeue(job_id)
            self.pool.cancel(slot)
        await asyncio.to_thread(self.pool.close)
        self.store.close()

    def wake(self) -> None:
        self._wake.set()

    def update_gauges(self) -> None:
        self.metrics.queue_depth.set(self.pool.waiting + self.store.count("queued"))
        self.metrics.in_flight.set(self.pool.in_flight)
        self.metrics.jobs_queued.set(self.store.count("queued"))

    # synchronous renders
    async def render_now(
        self,
        task: RenderTask,
        kind: str,
        abandoned: Callable[[], Awaitable[bool]] | None = None,
    ) -> dict[str, Any]:
        """Runs a task now; raises ProblemError 429 (queue full), 500 (worker died).

        ``abandoned`` (the request's ``is_disconnected``) cancels the render when it says so.
        """
        try:
            slot = self.pool.acquire()
        except QueueFull:
            self.metrics.rejected.inc()
            raise self.queue_full() from None
        started = time.monotonic()
        try:
            result = await self.pool.run(task, slot, abandoned)
        except WorkerDied as exc:
            raise ProblemError.from_dict(worker_died_problem(exc)) from None
        finally:
            self.pool.release(slot)
            self.wake()
        self.metrics.render_seconds.labels(kind).observe(time.monotonic() - started)
        if result.get("cancelled"):  # only a client that hung up cancels a synchronous render
            raise ProblemError(
                499,
                "Client closed request",
                "the client went away; the render was cancelled",
                slug="client-closed",
            )
        return result

    def queue_full(self) -> ProblemError:
        retry = str(self.settings.retry_after_seconds)
        return ProblemError(
            429,
            "Queue full",
            f"every worker is busy and {self.settings.queue_length} renders wait; retry later",
            headers={"Retry-After": retry},
        )

    # jobs
    def live_progress(self, job_id: str) -> float | None:
        slot = self._running.get(job_id)
        return None if slot is None else self.pool.slot_progress(slot)

    def cancel_running(self, job_id: str) -> None:
        slot = self._running.get(job_id)
        if slot is not None:
            self.pool.cancel(slot)

    async def _dispatch_loop(self) -> None:
        while True:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), timeout=1.0)
            self._wake.clear()
            try:
                while self.pool.ready and self.pool.has_idle_worker:
                    job = self.store.next_queued()
                    if job is None:
                        break
                    slot = self.pool.acquire()
                    self._running[job.id] = slot
                    task = asyncio.create_task(self._run_job(job, slot))
                    self._tasks.add(task)
                    task.add_done_callback(self._tasks.discard)
            except Exception:
                log.exception("job dispatcher failed; retrying")
                await asyncio.sleep(1.0)

    async def _expire_loop(self) -> None:
        while True:
            await asyncio.sleep(min(60.0, self.settings.job_retention_seconds))
            try:
                removed = await asyncio.to_thread(
                    self.store.expire, self.settings.job_retention_seconds
                )
                if removed:
                    log.info("expired old jobs", extra={"removed": removed})
            except Exception:
                log.exception("job expiry failed")

    async def _run_job(self, job: Job, slot: int) -> None:
        token = job_id_var.set(job.id)
        started = time.monotonic()
        try:
            document, scene_bytes, assets = await asyncio.to_thread(self.store.load_request, job)
            import json

            task = RenderTask(
                settings=job.settings,
                document=json.loads(document) if document is not None else None,
                scene_bytes=scene_bytes,
                filename=job.filename,
                assets=assets,
                outputs=job.requested_outputs,
                output_dir=str(self.store.output_dir(job.id)),
                time_limit_s=self.settings.render_seconds,
                limits=self.settings.limits,
                threads=self.settings.kernel_threads,
            )
            log.info("job started", extra={"attempt": job.attempts})
            try:
                result = await self.pool.run(task, slot)
            except WorkerDied as exc:
                self.store.finish(job.id, "failed", error=worker_died_problem(exc))
                log.warning("job failed: its worker died", extra={"error": str(exc)})
                return
            if result.get("ok"):
                finished = self.store.finish(
                    job.id,
                    "succeeded",
                    outputs=result["written"],
                    stats=result.get("stats"),
                    timings=result.get("timings_ms"),
                )
                log.info("job finished", extra={"status": "succeeded" if finished else "dropped"})
            elif result.get("cancelled"):
                self.store.finish(job.id, "cancelled")
                log.info("job cancelled")
            else:
                self.store.finish(job.id, "failed", error=result.get("problem"))
                log.info("job failed", extra={"error": (result.get("problem") or {}).get("detail")})
            self.metrics.render_seconds.labels("job").observe(time.monotonic() - started)
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            log.exception("job crashed")
            self.store.finish(
                job.id,
                "failed",
                error=ProblemError(500, "Internal error", f"{type(exc).__name__}: {exc}").body(),
            )
        finally:
            if self.store.get(job.id) is None:  # deleted while it ran: drop what it wrote
                self.store.delete(job.id)
            self._running.pop(job.id, None)
            self.pool.release(slot)
            job_id_var.reset(token)
            self.wake()
