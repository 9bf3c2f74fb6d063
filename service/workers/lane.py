"""A worker process and a duplex pipe to it (:class:`PipeLane`): each lane of the local worker
pool (service.workers.pool.SupervisedProcessPool).

Standard library only: a worker imports this module to run :func:`_lane_main`, and
nothing more than its tasks need (service.workers.pool imports the Dask client, seconds and
100 MB per process).
"""

from __future__ import annotations

import collections
import contextlib
import os
import struct
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.reduction import ForkingPickler
from typing import Any

FRAME_HEADER = struct.Struct("!i")
"""multiprocessing.connection's frame: the payload's length, then the payload."""


def send_framed(conn: Any, data: bytes | memoryview) -> None:
    """Writes one message to a multiprocessing Connection in its own framing (``recv`` and
    ``recv_bytes`` read it), header and payload in one write: ``send_bytes`` writes a payload
    over 16 KB after its header in a second write, and each write wakes the reader once (on a
    loaded machine a switch to it and back: the worker, then the lane's reader thread)."""
    payload = memoryview(data).cast("B")
    n = payload.nbytes
    if n > 0x7FFFFFFF:  # the long form of the header: send_bytes' own
        conn.send_bytes(payload)
        return
    header = FRAME_HEADER.pack(n)
    fd = conn.fileno()
    sent = os.writev(fd, [header, payload])  # one system call, no copy
    while sent < len(header):  # (a socket pair's buffer is far larger than a header)
        sent += os.write(fd, header[sent:])
    sent -= len(header)
    while sent < n:
        sent += os.write(fd, payload[sent:])


def _lane_main(conn: Any, initializer: Callable[..., Any] | None, initargs: tuple) -> None:
    """A lane's worker process: the initializer, then (fn, args, kwargs) from the pipe, each
    answered with (True, result) or (False, exception), until None or the pipe closes."""
    if initializer is not None:
        initializer(*initargs)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        fn, args, kwargs = message
        try:
            answer: tuple[bool, Any] = (True, fn(*args, **kwargs))
        except BaseException as exc:  # the caller's future gets it
            answer = (False, exc)
        try:
            data = ForkingPickler.dumps(answer)
        except Exception as exc:  # an unpicklable result or exception
            error = RuntimeError(f"the worker could not send its answer: {exc!r}")
            data = ForkingPickler.dumps((False, error))
        send_framed(conn, data)


INLINE_SEND_BYTES = 1 << 20
"""Pickled tasks up to this size are written to the worker's pipe by the submitting thread
(the event loop: a few µs); bigger ones by a thread of their own."""


class PipeLane(Executor):
    """One worker process and a duplex pipe to it: an Executor running one task at a time.

    A task goes down the pipe from the submitting thread when the worker is idle (else it
    waits here and goes when the previous answer comes back); one reader thread per lane takes
    the answers and completes the futures. A render's hand-over is then one pipe write to the
    worker and one wake-up of the reader, where ``ProcessPoolExecutor``'s goes through its
    management and queue-feeder threads both ways (bench/bench_service.py's ``pool`` stage).
    A worker that dies (SIGKILL, out of memory) fails its task and every waiting one with
    ``BrokenProcessPool``, and the lane takes no more (SupervisedProcessPool replaces it).
    """

    def __init__(
        self,
        context: Any,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple = (),
    ):
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_lane_main, args=(child, initializer, initargs), daemon=True
        )
        self._process.start()
        child.close()
        self._lock = threading.Lock()
        self._queued: collections.deque[tuple[Future, tuple]] = collections.deque()
        self._running: Future | None = None
        self._broken = False
        self._shutdown = False
        self._reader = threading.Thread(target=self._read, daemon=True, name="lane-reader")
        self._reader.start()

    @property
    def _processes(self) -> dict[int, Any]:
        """The live process by pid (what SupervisedProcessPool.pids reads)."""
        pid = self._process.pid
        return {} if pid is None or self._broken else {pid: self._process}

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        with self._lock:
            if self._broken:
                raise BrokenProcessPool("the worker process died")
            if self._shutdown:
                raise RuntimeError("the lane is shut down")
            self._queued.append((future, (fn, args, kwargs)))
            self._send_next()
        return future

    def _send_next(self) -> None:
        """Sends the first queued task that was not cancelled, if the worker is idle (lock
        held)."""
        while self._running is None and self._queued:
            future, message = self._queued.popleft()
            if not future.set_running_or_notify_cancel():
                continue
            try:
                data = ForkingPickler.dumps(message)
            except Exception as exc:  # the task could not be pickled: its failure alone
                future.set_exception(exc)
                continue
            self._running = future
            if len(data) > INLINE_SEND_BYTES:  # a big upload: not written from the event loop
                threading.Thread(target=self._send, args=(data,), daemon=True).start()
            else:
                self._send(data)
        if self._running is None and not self._queued and self._shutdown:
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(None)

    def _send(self, data: bytes | memoryview) -> None:
        # a worker that died as this was written: its reader sees the pipe's end and fails
        # the task with BrokenProcessPool
        with contextlib.suppress(OSError, ValueError):
            send_framed(self._conn, data)

    def _read(self) -> None:
        while True:
            try:
                ok, value = self._conn.recv()
            except (EOFError, OSError):
                break
            with self._lock:
                future, self._running = self._running, None
                self._send_next()
            if future is not None:
                (future.set_result if ok else future.set_exception)(value)
        with self._lock:
            self._broken = True  # the worker is gone: the lane takes nothing more
            running, self._running = self._running, None
            lost = [future for future, _ in self._queued]
            self._queued.clear()
        if running is not None:
            running.set_exception(BrokenProcessPool("the worker process died"))
        for future in lost:
            if future.set_running_or_notify_cancel():
                future.set_exception(BrokenProcessPool("the worker process died"))
        with contextlib.suppress(OSError):
            self._conn.close()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._shutdown = True
            if cancel_futures:
                for future, _ in self._queued:
                    future.cancel()
                self._queued.clear()
            self._send_next()  # the worker gets None once its tasks are done
        if wait:
            self._process.join()
            self._reader.join()
