"""Bands of rows drawn by forked processes writing into a shared frame (``threads > 1``).

A stopgap until the bands run on numba threads: ``fork`` children draw interleaved subsets of
the bands into the frame's anonymous shared mappings (see
:meth:`renderer.pipeline.composite.Frame.allocate`) and leave with an exit code.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from renderer.errors import RenderCancelled

CHILD_CANCELLED = 3
PARALLEL_MIN_PIXELS = 1 << 18
"""Frames smaller than this are drawn by one process whatever ``threads`` says."""

Bands = list[tuple[int, int]]


def draw_forked(
    draw: Callable[[Bands, bool], tuple[float, float]],
    bands: Bands,
    threads: int,
) -> tuple[float, float]:
    """Runs ``draw`` on interleaved subsets of the bands in ``threads`` processes (this one
    and forked children that write into the shared frame)."""
    children = []
    for worker in range(1, threads):
        pid = os.fork()
        if pid == 0:  # child: draw, then leave without running any of the parent's cleanup
            code = 1
            try:
                draw(bands[worker::threads], False)
                code = 0
            except RenderCancelled:
                code = CHILD_CANCELLED
            finally:
                os._exit(code)
        children.append(pid)
    try:
        result = draw(bands[0::threads], True)
    finally:
        codes = [os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for pid in children]
    if any(c == CHILD_CANCELLED for c in codes):
        raise RenderCancelled()
    if any(c != 0 for c in codes):
        raise RuntimeError(f"a band process failed (exit codes {codes})")
    return result
