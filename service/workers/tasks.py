"""What a worker process runs: load the scene, render it, encode the outputs.

Everything here executes in a worker (a pool process or a Dask worker), never in the service's
event loop. The boundary is typed: a :class:`RenderTask` goes in, a :class:`TaskResult` comes
out, both plain picklable dataclasses (no exception crosses the process boundary: a bad input
comes back as a ``problem`` result whose document is built by the service's one problem
builder, :class:`service.core.problems.ProblemError`), so any ``concurrent.futures.Executor``
can run :func:`run_task`.

Cancellation and progress use two shared arrays indexed by a *slot* the parent assigns to each
task: ``cancel_flags[slot]`` (int8, set by the parent) is polled by the renderer between tiles,
``progress[slot]`` (float64 in [0, 1]) is written by the renderer's progress callback.

A frame split into tiles (RenderPool, ``RENDER_TILE_SPLIT_PIXELS``) is one task per tile of rows
(``RenderTask.rows``), all polling their render's cancel flag; each writes its own progress and
pid entry (``RenderTask.progress_slot``) and gives back its outputs' planes, not files:
:func:`finish_tiles` stitches and encodes them once every tile is in.
"""

from __future__ import annotations

import errno
import io
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from renderer.errors import RenderCancelled, RenderInputError
from renderer.settings import Limits, RenderSettings
from service.core.problems import ProblemError

log = logging.getLogger("service.worker")

# Set in each worker by :func:`init_worker` (the pool's initializer).
_CANCEL_FLAGS: Any = None
_PROGRESS: Any = None
_PIDS: Any = None

CANCELLED = 1
"""``cancel_flags[slot]`` value: the client cancelled the job."""
TIMED_OUT = 2
"""``cancel_flags[slot]`` value: the parent's watchdog gave up on the render."""


class ExecutorLost(Exception):
    """The task was lost with the executor's scheduler (not a worker's death): submit it again.
    Raised by the Dask backend; here so that the pool catches it without importing Dask."""


@dataclass
class DrakeRequest:
    """The parts of Drake's ``POST /render`` form that change what the worker produces."""

    image_type: Literal["color", "depth", "label"]
    min_depth: float | None = None
    max_depth: float | None = None


@dataclass
class RenderTask:
    """One render to do; every field checked by the service before it is made.

    Attributes:
        settings: the validated settings (their limits already checked, once, by the API).
        limits: the configured limits (the loader's texture and triangle bounds).
        document: a JSON scene (``{"gltf": ...}``, ``{"glb": ...}`` or native), or None.
        scene_bytes, filename: an uploaded scene file (used when ``document`` is None).
        assets: uploaded files a ``.gltf`` may refer to, by file name.
        outputs: names of output files to encode (jobs, or ``POST /v1/render`` with
            ``settings.outputs``), or empty for ``settings.format``.
        output_dir: where to write ``outputs`` (jobs); None returns their bytes as ``parts``.
        slot: index into the shared cancel/progress arrays (None: not cancellable).
        time_limit_s: render time limit; the render stops at the next tile after it.
        drake: Drake protocol request, or None.
        threads: kernel threads of this render (the worker's share of the cores).
        rows: output rows [y0, y1) when this task is one tile of a split frame: the result
            holds the planes of its outputs' rows (``TaskResult.planes``), nothing encoded.
        progress_slot: index of this task's entries in the shared progress and pid arrays
            (None: ``slot``); each tile of a split frame has one of its own.
        cancel_event: on a Dask worker, the ``distributed.Event`` that cancels it; also the
            task's name in the progress events it logs (``dask_backend.PROGRESS_TOPIC``).
        frame: the frame of a batch (``settings.frames`` or ``settings.turntable``) to render;
            its outputs are written as ``frames/NNNN/<name>`` under ``output_dir``.
    """

    settings: RenderSettings
    limits: Limits
    document: dict[str, Any] | None = None
    scene_bytes: bytes | None = None
    filename: str = "scene.glb"
    assets: dict[str, bytes] = field(default_factory=dict)
    outputs: list[str] = field(default_factory=list)
    output_dir: str | None = None
    slot: int | None = None
    time_limit_s: float = 120.0
    drake: DrakeRequest | None = None
    threads: int = 1
    cancel_event: str | None = None
    rows: tuple[int, int] | None = None
    progress_slot: int | None = None
    frame: int | None = None

    @property
    def output_names(self) -> list[str]:
        """The outputs this task makes: ``outputs``, or the one ``settings.format`` names."""
        from renderer.outputs import FORMAT_OUTPUTS

        return list(self.outputs) or [FORMAT_OUTPUTS[self.settings.format]]


@dataclass
class TaskResult:
    """What a render task gives back: exactly one of ``ok``, ``cancelled`` or ``problem``.

    Attributes:
        status: ``"ok"`` (``body``/``written`` hold the outputs), ``"cancelled"`` (the client
            cancelled or hung up) or ``"problem"`` (``problem`` is the problem document).
        body, media_type: the encoded image of a synchronous render.
        written: output names written under the task's ``output_dir`` (jobs).
        parts: ``(name, media type, bytes)`` of each of the task's ``outputs`` when it has no
            ``output_dir`` (``POST /v1/render`` with ``settings.outputs``).
        stats: ``triangles``, ``pixels``, ``warnings``, ``scene_cached`` (the scene, a file
            or an inline document, was loaded by an earlier task of this worker).
        timings_ms: ``load``, ``render``, ``encode``.
        problem: an RFC 9457 document made by :class:`ProblemError` (``body()``).
        stage: of a cancelled task, the stage it stopped in: ``load`` (the scene loader
            noticed), ``render``, ``encode``, or ``""`` (its worker was killed).
        planes: of a tile's task, each output's planes (renderer.outputs.output_planes) of
            the tile's rows, by output name.
    """

    status: Literal["ok", "cancelled", "problem"]
    body: bytes | None = None
    media_type: str = ""
    written: list[str] = field(default_factory=list)
    parts: list[tuple[str, str, bytes]] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)
    timings_ms: dict[str, float] = field(default_factory=dict)
    problem: dict[str, Any] | None = None
    stage: str = ""
    planes: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def cancelled(self) -> bool:
        return self.status == "cancelled"

    @classmethod
    def failed(cls, problem: ProblemError) -> TaskResult:
        return cls("problem", problem=problem.body())

    @classmethod
    def was_cancelled(cls, stage: str = "") -> TaskResult:
        return cls("cancelled", stage=stage)

    def error(self) -> ProblemError:
        """The problem as the exception the routes raise."""
        assert self.problem is not None, self.status
        return ProblemError.from_dict(self.problem)


def timeout_problem(limit_s: float) -> ProblemError:
    return ProblemError(
        504, "Render time limit", f"the render passed its time limit of {limit_s:g} s"
    )


def init_worker(
    cancel_flags: Any,
    progress: Any,
    pids: Any,
    parent_pid: int = 0,
    kernel_threads: int = 1,
    texture_cache_bytes: int | None = None,
    scene_cache_bytes: int | None = None,
    prepared_cache_bytes: int | None = None,
) -> None:
    """Pool initializer: dies with the service, keeps the shared arrays, sets this worker's
    kernel threads and cache sizes, and loads every compiled kernel (so that no request pays
    a compile)."""
    global _CANCEL_FLAGS, _PROGRESS, _PIDS
    forked = _PRELOADED_IN not in (0, os.getpid())  # forked from the pool's fork server
    if parent_pid != os.getpid():  # a process of its own (not a thread of the service)
        # a forked worker's parent is the fork server, which exits with the service
        _die_with_parent(_PRELOADED_IN if forked else parent_pid)
    _CANCEL_FLAGS, _PROGRESS, _PIDS = cancel_flags, progress, pids
    setup_worker(
        kernel_threads,
        texture_cache_bytes,
        scene_cache_bytes,
        prepared_cache_bytes,
        load_kernels=not forked,
    )


_PRELOADED_IN = 0
"""The id of the process that ran :func:`preload_kernels` (the pool's fork server), or 0."""


def preload_kernels() -> None:
    """Loads the renderer and every compiled kernel into this process, the worker pool's fork
    server (service.workers.preload), so that the workers forked from it start with them
    loaded. A failure is logged: each worker then loads the kernels itself."""
    global _PRELOADED_IN
    from renderer.kernels import compile_kernels

    try:
        seconds = compile_kernels()
    except Exception:
        log.exception("the fork server could not load the kernels; each worker will")
        return
    _PRELOADED_IN = os.getpid()
    log.info("fork server %d: kernels ready in %.2f s", os.getpid(), seconds)


def setup_worker(
    kernel_threads: int,
    texture_cache_bytes: int | None = None,
    scene_cache_bytes: int | None = None,
    prepared_cache_bytes: int | None = None,
    *,
    load_kernels: bool = True,
) -> None:
    """What every render worker does once (pool process or Dask worker): its kernel threads,
    its texture, scene and prepared-scene cache bounds (``RENDER_TEXTURE_CACHE_BYTES``,
    ``RENDER_SCENE_CACHE_BYTES``, ``RENDER_PREPARED_CACHE_BYTES``; None: the renderer's
    default), freed frame memory kept for the next frame
    (renderer.kernels.retain_freed_memory) and the compiled kernels loaded (unless
    ``load_kernels`` is False: a worker forked with them loaded)."""
    from renderer.kernels import compile_kernels, retain_freed_memory, set_kernel_threads
    from renderer.loading import SCENE_CACHE
    from renderer.pipeline.prepared import PREPARED_SCENES
    from renderer.textures import TEXTURE_CACHE

    if texture_cache_bytes is not None:
        TEXTURE_CACHE.max_bytes = texture_cache_bytes
    if scene_cache_bytes is not None:
        SCENE_CACHE.max_bytes = scene_cache_bytes
    if prepared_cache_bytes is not None:
        PREPARED_SCENES.max_bytes = prepared_cache_bytes
    set_kernel_threads(kernel_threads)
    retain_freed_memory()
    seconds = compile_kernels() if load_kernels else 0.0
    log.info("worker %d: kernels ready in %.2f s, %d threads", os.getpid(), seconds, kernel_threads)


def _die_with_parent(parent_pid: int) -> None:
    """A worker must not outlive a service that was SIGKILLed: on Linux the kernel sends it
    SIGKILL when its parent dies (``PR_SET_PDEATHSIG``); elsewhere a thread polls the parent."""
    import ctypes
    import signal
    import threading

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0:  # PR_SET_PDEATHSIG
            if parent_pid and os.getppid() != parent_pid:  # it died before prctl took effect
                os._exit(1)
            return
    except (OSError, AttributeError):
        pass

    def watch() -> None:
        while os.getppid() == parent_pid or not parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def warm_up(delay_s: float = 0.0) -> int:
    """A no-op task that makes the pool start a process; returns that process's id."""
    time.sleep(delay_s)
    return os.getpid()


def run_task(task: RenderTask) -> TaskResult:
    """Runs one render task in this process; never raises (every failure is a result)."""
    slot = task.slot
    entry = slot if task.progress_slot is None else task.progress_slot
    started = time.monotonic()
    deadline = started + task.time_limit_s
    if entry is not None and _PIDS is not None:
        _PIDS[entry] = os.getpid()
        _PROGRESS[entry] = 0.0
    timed_out = False
    remote = None
    if task.cancel_event is not None and _CANCEL_FLAGS is None:  # on a Dask worker
        from service.workers.dask_backend import remote_cancel_poll

        remote = remote_cancel_poll(task.cancel_event)

    def cancel() -> bool:
        nonlocal timed_out
        if slot is not None and _CANCEL_FLAGS is not None and _CANCEL_FLAGS[slot]:
            timed_out = _CANCEL_FLAGS[slot] == TIMED_OUT
            return True
        if remote is not None and remote():
            return True
        if time.monotonic() > deadline:
            timed_out = True
            return True
        return False

    publish = None
    if task.cancel_event is not None and _PROGRESS is None:  # on a Dask worker
        from service.workers.dask_backend import remote_progress

        publish = remote_progress(task.cancel_event)

    def progress(fraction: float) -> None:
        fraction = float(min(max(fraction, 0.0), 1.0))
        if entry is not None and _PROGRESS is not None:
            _PROGRESS[entry] = fraction
        if publish is not None:
            publish(fraction)

    stage = _Stage()
    try:
        return _run(task, cancel, progress, started, stage)
    except RenderCancelled:
        if timed_out:
            return TaskResult.failed(timeout_problem(task.time_limit_s))
        return TaskResult.was_cancelled(stage.now)
    except RenderInputError as exc:
        from service.core.problems import problem_from_input_error

        return TaskResult.failed(problem_from_input_error(exc))
    except MemoryError:
        return TaskResult.failed(
            ProblemError(413, "Over a configured limit", "the render ran out of memory")
        )
    except OSError as exc:
        if exc.errno in DISK_FULL_ERRNOS:
            return TaskResult.failed(disk_full_problem(exc))
        log.exception("render failed")
        return TaskResult.failed(internal_problem(exc))
    except Exception as exc:  # a renderer bug: a 500 naming it, never a dead worker
        log.exception("render failed")
        return TaskResult.failed(internal_problem(exc))
    finally:
        if entry is not None and _PIDS is not None:
            _PIDS[entry] = 0
        _release_textures()


def _release_textures() -> None:
    """With ``RENDER_TEXTURE_CACHE_BYTES=0`` no decoded texture outlives its render."""
    from renderer.textures import TEXTURE_CACHE

    if TEXTURE_CACHE.max_bytes == 0:
        TEXTURE_CACHE.clear()


DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)
"""Errors of a data disk that cannot take more bytes (full, over quota or size, read-only)."""


def internal_problem(exc: BaseException) -> ProblemError:
    """A renderer bug as a 500 naming it."""
    return ProblemError(500, "Internal error", f"{type(exc).__name__}: {exc}")


def disk_full_problem(exc: OSError) -> ProblemError:
    """The 503 of a write refused by the data disk (the job may be retried once there is
    room); ``Retry-After`` is added by the service when it answers a request with it."""
    reason = os.strerror(exc.errno) if exc.errno else str(exc)
    return ProblemError(
        503,
        "Data disk full",
        f"the service could not write to its data disk: {reason}",
        slug="disk-full",
    )


class _Stage:
    """The stage a task is in: ``load``, ``render`` (from the moment the scene is loaded),
    ``encode``."""

    now = "load"


def _run(task: RenderTask, cancel, progress, started: float, stage: _Stage) -> TaskResult:
    from renderer.loading import SCENE_CACHE
    from renderer.render import render

    settings, limits = task.settings, task.limits
    # a scene sent again (one scene from many cameras), as a file or inline, is loaded once
    # per worker
    if task.document is not None:
        scene, cached = SCENE_CACHE.load_document(
            task.document, task.assets or None, limits, cancel=cancel
        )
    else:
        scene, cached = SCENE_CACHE.load(
            task.scene_bytes or b"", task.filename, task.assets or None, limits, cancel=cancel
        )
    stage.now = "render"
    if cancel():  # a client gone as the scene loaded: no render for nobody
        raise RenderCancelled()
    output_dir = None if task.output_dir is None else Path(task.output_dir)
    prefix = ""
    if task.frame is not None:
        from renderer.batch import frame_output, scene_frame_settings

        settings = scene_frame_settings(settings, task.frame, scene)
        prefix = frame_output(task.frame, "")
        if output_dir is not None:
            output_dir = output_dir / prefix
    loaded = time.monotonic()
    if task.drake is not None and task.drake.image_type == "label":
        scene = label_scene(scene)
    # render() checks the scene's triangles against the limits (the settings were checked
    # by the API when the request came in)
    result = render(
        scene,
        settings,
        limits,
        cancel=cancel,
        progress=lambda f: progress(RENDER_SHARE * f),
        threads=task.threads,
        rows=task.rows,
    )
    progress(RENDER_SHARE)
    stage.now = "encode"
    rendered = time.monotonic()
    out = TaskResult("ok")
    if task.rows is not None:  # a tile: its rows of each output, stitched by finish_tiles
        from renderer.outputs import output_planes

        out.planes = {
            name: {
                key: np.ascontiguousarray(plane)
                for key, plane in output_planes(result, name, settings).items()
            }
            for name in task.output_names
        }
    elif task.drake is not None:
        out.body, out.media_type = encode_drake(result, settings, task.drake)
    else:
        from renderer.outputs import encode_output

        def encode(name: str) -> bytes:
            return encode_output(result, name, settings)

        deliver(out, task, encode, progress, output_dir=output_dir, prefix=prefix)
        progress(1.0)  # (a tile's share ends at rendering: the service encodes the frame)
    finished = time.monotonic()
    stats = dict(result.stats)
    from renderer.outputs import output_warnings

    lost = [] if task.drake is not None else output_warnings(result, task.output_names, settings)
    out.stats = {
        "triangles": int(stats.get("triangles", 0)),
        "pixels": int(stats.get("pixels", settings.width * settings.height)),
        "warnings": list(getattr(scene, "warnings", []) or []) + lost,
        "scene_cached": cached,
    }
    out.timings_ms = {
        "load": round((loaded - started) * 1000, 3),
        "render": round((rendered - loaded) * 1000, 3),
        "encode": round((finished - rendered) * 1000, 3),
    }
    return out


RENDER_SHARE = 0.9
"""The part of a task's progress that is rendering; encoding the outputs is the rest."""


def _encoded(progress: Any, index: int, count: int) -> None:
    if progress is not None:
        progress(RENDER_SHARE + (1.0 - RENDER_SHARE) * (index + 1) / max(count, 1))


def deliver(
    out: TaskResult,
    task: RenderTask,
    encode: Callable[[str], bytes],
    progress: Any = None,
    *,
    output_dir: Path | None = None,
    prefix: str = "",
) -> None:
    """Puts a render's encoded outputs where the task wants them: files under its
    ``output_dir`` (``out.written``; ``output_dir``/``prefix``: a batch frame's folder
    ``frames/NNNN/`` under it), ``out.parts`` for its ``outputs``, or ``out.body`` in
    ``settings.format``. ``encode(name)`` gives an output's bytes."""
    if output_dir is None and task.output_dir is not None:
        output_dir = Path(task.output_dir)
    if output_dir is not None:
        names = write_outputs(encode, task.outputs, output_dir, progress)
        out.written = [prefix + name for name in names]
    elif task.outputs:
        out.parts = encode_outputs(encode, task.outputs, progress)
    else:
        from renderer.outputs import MEDIA_TYPES

        (name,) = task.output_names
        out.body, out.media_type = encode(name), MEDIA_TYPES[task.settings.format]


def finish_tiles(task: RenderTask, tiles: list[TaskResult]) -> TaskResult:
    """The result of a split frame from its tiles' results (top first, every one ok): each
    output's planes stitched, encoded and delivered as the whole frame's task would.

    Runs in the service's process (in a thread): stitching and compressing need numpy, zlib
    and OpenEXR, no kernel. The timings are the slowest tile's load and render, and the
    stitching and encoding here.
    """
    from renderer.outputs import pack_output, stitch_planes

    started = time.monotonic()

    def encode(name: str) -> bytes:
        return pack_output(name, stitch_planes([tile.planes[name] for tile in tiles]))

    out = TaskResult("ok")
    deliver(out, task, encode)
    first = tiles[0]
    out.stats = {
        "triangles": first.stats.get("triangles", 0),
        "pixels": sum(int(tile.stats.get("pixels", 0)) for tile in tiles),
        "warnings": list(
            dict.fromkeys(w for tile in tiles for w in tile.stats.get("warnings", []))
        ),
        "tiles": len(tiles),
    }
    out.timings_ms = {
        "load": max(tile.timings_ms.get("load", 0.0) for tile in tiles),
        "render": max(tile.timings_ms.get("render", 0.0) for tile in tiles),
        "encode": round((time.monotonic() - started) * 1000, 3),
    }
    return out


def write_outputs(
    encode: Callable[[str], bytes], names: list[str], directory: Path, progress: Any = None
) -> list[str]:
    """Encodes each named output (``encode(name)``: its bytes) and writes it atomically under
    ``directory``; progress moves from 0.9 to 1 as each is written."""
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for index, name in enumerate(names):
        data = encode(name)
        tmp = directory / f".{name}.tmp"
        try:
            tmp.write_bytes(data)
            os.replace(tmp, directory / name)
        except OSError:  # a full disk leaves no partial file behind
            tmp.unlink(missing_ok=True)
            raise
        written.append(name)
        _encoded(progress, index, len(names))
    return written


def encode_outputs(
    encode: Callable[[str], bytes], names: list[str], progress: Any = None
) -> list[tuple[str, str, bytes]]:
    """``(name, media type, bytes)`` of each named output (``POST /v1/render`` with
    ``settings.outputs``)."""
    from renderer.outputs import OUTPUT_MEDIA_TYPES

    parts = []
    for index, name in enumerate(names):
        parts.append((name, OUTPUT_MEDIA_TYPES[name], encode(name)))
        _encoded(progress, index, len(names))
    return parts


def label_scene(scene: Any) -> Any:
    """The scene prepared for Drake's label images: every surface its exact base colour.

    Textures, vertex colours and procedural textures are dropped and every material is unlit
    and opaque, so an unlit, single-sample, linear render gives ``round(255 · baseColor.rgb)``.
    """
    materials = [
        replace(m, textures={}, unlit=True, solid_texture=None, alpha_mode="opaque")
        for m in scene.materials
    ]
    meshes = [
        replace(mesh, primitives=[replace(p, colors=None) for p in mesh.primitives])
        for mesh in scene.meshes
    ]
    return replace(scene, materials=materials, meshes=meshes)


def drake_depth(depth: np.ndarray, min_depth: float, max_depth: float) -> np.ndarray:
    """Drake's depth ranges applied to (H, W) float32 metres: 0 below, +inf beyond or empty."""
    out = np.asarray(depth, np.float32).copy()
    out[~np.isfinite(out)] = np.inf
    out[out > max_depth] = np.inf
    out[out < min_depth] = 0.0
    return out


def encode_drake(result: Any, settings: Any, drake: DrakeRequest) -> tuple[bytes, str]:
    """Drake's reply body: RGBA PNG (colour, label) or float32 TIFF depth in metres."""
    from PIL import Image

    from renderer.outputs import encode_output, encode_png

    if drake.image_type == "depth":
        lo = drake.min_depth if drake.min_depth is not None else 0.0
        hi = drake.max_depth if drake.max_depth is not None else float("inf")
        depth = np.ascontiguousarray(drake_depth(result.depth, lo, hi))
        buffer = io.BytesIO()
        Image.fromarray(depth).save(buffer, format="TIFF", compression="tiff_deflate")
        return buffer.getvalue(), "image/tiff"
    if drake.image_type == "label":
        rgb = np.clip(np.rint(np.asarray(result.color[..., :3], np.float64) * 255.0), 0, 255)
        empty = np.asarray(result.labels) == 0
        rgb[empty] = 255.0
        return encode_png(rgb.astype(np.uint8)), "image/png"
    return encode_output(result, "color.png", settings), "image/png"
