"""Which implementation runs the hot stages: compiled numba kernels or the numpy reference.

Both implementations compute the same thing. The numba kernels (``@njit(cache=True)``, bands
or tiles in ``prange``) are what a render uses by default; the numpy code is the readable
reference the tests compare them against (identical triangle ids, coverage and depth; colour
within 1e-5). Select one with the ``RENDER_KERNELS`` environment variable or a ``kernels``
argument; ``render()`` holds its choice in a context variable for the stages it calls
(:func:`using_kernels`), so every stage of one render uses the same implementation.

Threads: numba's thread pool uses every core unless :func:`set_kernel_threads` says otherwise
(the service gives each of its N worker processes its share of the cores). The threading layer
is numba's ``workqueue``: its idle threads sleep, where GNU OpenMP's spin and took the other
core from the numpy code between kernels (sphere_100k at 1024²: 173 ms against 569 ms on this
2-core machine); it is fork-safe; it runs one parallel region at a time per process, so
``render()`` holds :data:`KERNEL_LOCK` while it runs (renders from several threads of one
process take turns instead of aborting). ``NUMBA_THREADING_LAYER`` still overrides it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from threading import RLock
from typing import Literal, get_args

import numba

if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"
KERNEL_LOCK = RLock()
"""Held by a render while its kernels run: one parallel region at a time per process."""

Kernels = Literal["numba", "numpy"]
KERNELS: tuple[str, ...] = get_args(Kernels)
"""The implementations, the default first."""
KERNELS_ENV = "RENDER_KERNELS"
_ACTIVE: ContextVar[str | None] = ContextVar("renderer_kernels", default=None)


def resolve_kernels(kernels: str | None = None) -> Kernels:
    """The implementation to use: ``kernels`` if given, else the one of the enclosing
    :func:`using_kernels` block, else ``$RENDER_KERNELS``, else numba.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    name = kernels if kernels is not None else _ACTIVE.get()
    if name is None:
        name = os.environ.get(KERNELS_ENV, KERNELS[0])
    if name not in KERNELS:
        raise ValueError(f"kernels must be one of {', '.join(KERNELS)}, not {name!r}")
    return name  # type: ignore[return-value]


def set_kernel_threads(threads: int) -> int:
    """Sets the numba threads of this process (clamped to [1, the cores numba saw]).

    Returns:
        The number of threads now in use.
    """
    n = max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(n)
    return n


@contextmanager
def kernel_threads(threads: int | None) -> Iterator[None]:
    """Runs the block with ``threads`` numba threads (None: leave the setting as it is), then
    restores the previous setting."""
    if threads is None:
        yield
        return
    previous = numba.get_num_threads()
    set_kernel_threads(threads)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


@contextmanager
def using_kernels(kernels: str | None) -> Iterator[Kernels]:
    """Makes ``kernels`` (resolved) the implementation of every stage called in the block."""
    name = resolve_kernels(kernels)
    token = _ACTIVE.set(name)
    try:
        yield name
    finally:
        _ACTIVE.reset(token)
