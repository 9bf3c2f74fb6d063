"""``dask worker tcp://… --nthreads 1 --preload service.workers.dask_preload``: the worker
gets its kernel threads (``RENDER_RENDER_THREADS``, default 1) and texture cache bound
(``RENDER_TEXTURE_CACHE_BYTES``) and loads every compiled kernel before it joins the
scheduler, so that no render pays a compile."""

from __future__ import annotations

from typing import Any


def dask_setup(worker: Any) -> None:
    from service.workers.dask_backend import _setup_this_worker

    _setup_this_worker()
