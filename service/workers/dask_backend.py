"""The Dask distributed backend (``RENDER_EXECUTOR=dask``, ``RENDER_DASK_SCHEDULER=tcp://…``).

The renderer runs on Dask workers; the API keeps the jobs (the store, the dispatcher, the fair
turns of pool.py). :class:`DaskExecutor` is a ``concurrent.futures.Executor`` over a
``distributed.Client``, so :class:`service.workers.pool.RenderPool` drives it as it drives the
local processes. What differs, and how:

- **Workers.** Start them with ``dask worker tcp://… --nthreads 1 --preload
  service.workers.dask_preload`` (a process runs one render's kernels at a time,
  renderer.kernels.KERNEL_LOCK): the preload gives each its kernel threads
  (``RENDER_RENDER_THREADS``, default 1) and texture cache bound, and loads the compiled
  kernels before the worker joins. The client also registers :class:`RenderWorkerPlugin`,
  which does the same on workers started without it.
- **A worker's death.** The scheduler reruns its task on another worker (Dask's own rule: a
  task is given up after ``distributed.scheduler.allowed-failures`` deaths, then
  :class:`~service.workers.pool.WorkerDied`).
- **The scheduler's loss.** Every future is lost with it; the client reconnects when the
  scheduler is back. A task lost that way raises :class:`ExecutorLost`, and the pool submits it
  again once the client is connected, without counting an attempt: an accepted job is never
  lost (it is in the store) nor failed for it.
- **Cancellation.** A ``distributed.Event`` per task (``RenderTask.cancel_event``), polled by
  the render at most every 0.25 s; the time limit is enforced in the worker as everywhere.
  There are no worker pids to kill: a render past its limit is abandoned, not killed.
- **Progress.** No shared memory either: a render logs ``[its cancel event's name, fraction]``
  under the topic :data:`PROGRESS_TOPIC` (``Worker.log_event``, batched with the worker's
  other messages, at most every 0.2 s); the client subscribes (``Client.subscribe_topic``,
  again after a scheduler restart) and the pool writes it into the task's progress slot, so a
  job's progress moves while it renders, as with local workers.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Any

from service.workers.tasks import ExecutorLost

log = logging.getLogger("service.dask")

PROGRESS_TOPIC = "render-progress"
"""The event topic of renders' progress on Dask workers: ``[cancel event name, fraction]``."""
PROGRESS_INTERVAL_S = 0.2
"""A render logs its progress at most this often (and always once done)."""


def _setup_this_worker() -> None:
    from service.workers.tasks import setup_worker

    threads = int(os.environ.get("RENDER_RENDER_THREADS") or 1)
    caches = [
        os.environ.get(f"RENDER_{name}_CACHE_BYTES") for name in ("TEXTURE", "SCENE", "PREPARED")
    ]
    setup_worker(threads, *(int(value) if value else None for value in caches))


try:
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - dask is a dependency
    _WorkerPlugin = object  # type: ignore[assignment,misc]


class RenderWorkerPlugin(_WorkerPlugin):
    """Sets a Dask worker up for renders (kernel threads, texture cache, kernels loaded)."""

    name = "render-worker"

    def setup(self, worker: Any) -> None:
        _setup_this_worker()


class DaskExecutor(concurrent.futures.Executor):
    """``submit(fn, *args)`` runs ``fn`` on a Dask worker; a ``concurrent.futures.Future``
    comes back (``pure=False``: every submission is a task of its own).

    Args:
        address: the scheduler, ``tcp://host:port``.
        connect_timeout_s: how long the first connection may take.
    """

    remote_cancel = True  # RenderPool: cancel through a distributed.Event, not shared memory

    def __init__(self, address: str, connect_timeout_s: float = 30.0):
        from distributed import Client

        self.address = address
        self.client = Client(address, timeout=connect_timeout_s, set_as_default=False)
        self.client.register_plugin(RenderWorkerPlugin())
        self.on_progress: Callable[[str, float], None] | None = None  # set by RenderPool
        self.client.subscribe_topic(PROGRESS_TOPIC, self._progress_event)
        self._ours: set[str] = set()  # keys we cancelled ourselves
        self._lock = threading.Lock()
        self.restarts = 0

    @property
    def connected(self) -> bool:
        return self.client.status == "running" and bool(self._workers())

    def _workers(self) -> dict:
        try:
            return self.client.scheduler_info(n_workers=-1).get("workers", {})
        except Exception:  # not connected right now
            return {}

    def worker_count(self) -> int:
        return len(self._workers())

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any):
        out: concurrent.futures.Future = concurrent.futures.Future()
        try:
            future = self.client.submit(fn, *args, pure=False, **kwargs)
        except Exception as exc:  # no scheduler right now
            out.set_exception(ExecutorLost(f"the Dask scheduler is unreachable: {exc}"))
            return out
        out.dask_key = future.key  # type: ignore[attr-defined]
        out._dask_future = future  # type: ignore[attr-defined]  (kept alive until done)

        def done(f: Any) -> None:
            if out.done():
                return
            try:
                out.set_result(f.result())
            except BaseException as exc:  # noqa: BLE001 - every outcome is the caller's
                out.set_exception(self._translate(f, exc))

        future.add_done_callback(done)
        return out

    def _translate(self, future: Any, exc: BaseException) -> BaseException:
        from concurrent.futures.process import BrokenProcessPool

        from distributed.client import FutureCancelledError

        name = type(exc).__name__
        if name == "KilledWorker":  # died on allowed-failures workers in a row
            return BrokenProcessPool(f"the task's Dask workers died: {exc}")
        cancelled = isinstance(exc, FutureCancelledError | concurrent.futures.CancelledError)
        if cancelled or name in ("CancelledError", "CommClosedError"):
            with self._lock:
                ours = future.key in self._ours
                self._ours.discard(future.key)
            if not ours:
                return ExecutorLost(f"the task was lost with the Dask scheduler ({name})")
        return exc

    def abandon(self, future: concurrent.futures.Future) -> None:
        """Drops a task we gave up on (its time limit passed)."""
        key = getattr(future, "dask_key", None)
        dask_future = getattr(future, "_dask_future", None)
        if key is None or dask_future is None:
            return
        with self._lock:
            self._ours.add(key)

        def cancel() -> None:  # a round trip: never on the event loop
            with contextlib.suppress(Exception):  # the scheduler may be gone too
                dask_future.cancel()

        threading.Thread(target=cancel, daemon=True, name="dask-abandon").start()

    def _progress_event(self, event: tuple[float, Any]) -> None:
        """A render's progress event (on the client's event loop thread)."""
        _, message = event
        handler = self.on_progress
        with contextlib.suppress(Exception):  # a malformed event is dropped
            name, fraction = message
            if handler is not None:
                handler(str(name), float(fraction))

    def set_cancel(self, name: str) -> None:
        """Sets the cancel event a render polls (RenderTask.cancel_event)."""
        from distributed import Event

        try:
            Event(name, client=self.client).set()
        except Exception as exc:  # noqa: BLE001 - best effort, as documented
            log.warning("could not set a cancel event", extra={"error": str(exc)})

    def clear_cancel(self, name: str) -> None:
        from distributed import Event

        with contextlib.suppress(Exception):
            Event(name, client=self.client).clear()

    def wait_connected(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.connected:  # a new scheduler knows nothing of our subscription
                with contextlib.suppress(Exception):
                    self.client.subscribe_topic(PROGRESS_TOPIC, self._progress_event)
                return True
            time.sleep(0.2)
        return False

    def pids(self) -> list[int]:
        return []

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with contextlib.suppress(Exception):
            self.client.close(timeout=5)


def remote_cancel_poll(name: str) -> Callable[[], bool]:
    """A cancel check for a render on a Dask worker: the task's Event, read at most every
    0.25 s (a round trip to the scheduler), False when the scheduler cannot be asked."""
    from distributed import Event

    event = Event(name)
    state = {"at": 0.0, "set": False}

    def poll() -> bool:
        now = time.monotonic()
        if state["set"] or now - state["at"] < 0.25:
            return state["set"]
        state["at"] = now
        try:
            state["set"] = bool(event.is_set())
        except Exception:  # noqa: BLE001
            return False
        return state["set"]

    return poll


def remote_progress(name: str) -> Callable[[float], None]:
    """A progress callback for a render on a Dask worker: ``[name, fraction]`` logged as an
    event under :data:`PROGRESS_TOPIC` (``Worker.log_event``: batched, no round trip), at
    most every :data:`PROGRESS_INTERVAL_S` and always at 1.0; the API's client receives it
    (``Client.subscribe_topic``) and the pool shows it as the slot's progress."""
    from distributed import get_worker

    try:
        worker = get_worker()
    except ValueError:  # not on a worker (a test calling run_task directly)
        return lambda fraction: None
    state = {"at": 0.0}

    def publish(fraction: float) -> None:
        now = time.monotonic()
        if fraction < 1.0 and now - state["at"] < PROGRESS_INTERVAL_S:
            return
        state["at"] = now
        with contextlib.suppress(Exception):  # best effort, as the cancel poll
            worker.log_event(PROGRESS_TOPIC, [name, round(fraction, 4)])

    return publish
