"""Which implementation runs the hot stages: compiled numba kernels or the numpy reference.

Both implementations compute the same thing. The numba kernels (``@njit(cache=True)``, bands
or tiles in ``prange``) are what a render uses by default; the numpy code is the readable
reference the tests compare them against (identical triangle ids, coverage and depth; colour
within 1e-5). Select one with the ``RENDER_KERNELS`` environment variable or a ``kernels``
argument (the argument wins).

Threads: numba's thread pool uses every core unless :func:`set_kernel_threads` says otherwise
(the service gives each of its N worker processes its share of the cores).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal, get_args

Kernels = Literal["numba", "numpy"]
KERNELS: tuple[str, ...] = get_args(Kernels)
"""The implementations, the default first."""
KERNELS_ENV = "RENDER_KERNELS"


def resolve_kernels(kernels: str | None = None) -> Kernels:
    """The implementation to use: ``kernels`` if given, else ``$RENDER_KERNELS``, else numba.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    name = kernels if kernels is not None else os.environ.get(KERNELS_ENV, KERNELS[0])
    if name not in KERNELS:
        raise ValueError(f"kernels must be one of {', '.join(KERNELS)}, not {name!r}")
    return name  # type: ignore[return-value]


def set_kernel_threads(threads: int) -> int:
    """Sets the numba threads of this process (clamped to [1, the cores numba saw]).

    Returns:
        The number of threads now in use.
    """
    import numba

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
    import numba

    previous = numba.get_num_threads()
    set_kernel_threads(threads)
    try:
        yield
    finally:
        numba.set_num_threads(previous)
