"""What a worker process runs: load the scene, render it, encode the outputs.

Everything here executes in a pool process, never in the service's event loop. A task and its
result are plain picklable data (no exceptions cross the process boundary: a bad input comes
back as a problem dict), so any ``concurrent.futures.Executor`` can run :func:`run_task`.

Cancellation and progress use two shared arrays indexed by a *slot* the parent assigns to each
task: ``cancel_flags[slot]`` (int8, set by the parent) is polled by the renderer between tiles,
``progress[slot]`` (float64 in [0, 1]) is written by the renderer's progress callback.
"""

from __future__ import annotations

import io
import logging
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from renderer.errors import RenderCancelled, RenderInputError

log = logging.getLogger("service.worker")

# Set in each worker by :func:`init_worker` (the pool's initializer).
_CANCEL_FLAGS: Any = None
_PROGRESS: Any = None
_PIDS: Any = None

CANCELLED = 1
"""``cancel_flags[slot]`` value: the client cancelled the job."""
TIMED_OUT = 2
"""``cancel_flags[slot]`` value: the parent's watchdog gave up on the render."""


@dataclass
class DrakeRequest:
    """The parts of Drake's ``POST /render`` form that change what the worker produces."""

    image_type: str  # "color" | "depth" | "label"
    min_depth: float | None = None
    max_depth: float | None = None


@dataclass
class RenderTask:
    """One render to do.

    Attributes:
        settings: ``RenderSettings.model_dump()`` (already validated by the service).
        document: a JSON scene (``{"gltf": ...}``, ``{"glb": ...}`` or native), or None.
        scene_bytes, filename: an uploaded scene file (used when ``document`` is None).
        assets: uploaded files a ``.gltf`` may refer to, by file name.
        outputs: names of output files to encode (jobs, or ``POST /v1/render`` with
            ``settings.outputs``), or empty for ``settings.format``.
        output_dir: where to write ``outputs`` (jobs); None returns their bytes as ``parts``.
        slot: index into the shared cancel/progress arrays (None: not cancellable).
        time_limit_s: render time limit; the render stops at the next tile after it.
        limits: ``renderer.settings.Limits`` (picklable dataclass).
        drake: Drake protocol request, or None.
        threads: kernel threads of this render (the worker's share of the cores).
    """

    settings: dict[str, Any]
    document: dict[str, Any] | None = None
    scene_bytes: bytes | None = None
    filename: str = "scene.glb"
    assets: dict[str, bytes] = field(default_factory=dict)
    outputs: list[str] = field(default_factory=list)
    output_dir: str | None = None
    slot: int | None = None
    time_limit_s: float = 120.0
    limits: Any = None
    drake: DrakeRequest | None = None
    threads: int = 1


def init_worker(
    cancel_flags: Any, progress: Any, pids: Any, parent_pid: int = 0, kernel_threads: int = 1
) -> None:
    """Pool initializer: dies with the service, keeps the shared arrays, sets this worker's
    kernel threads and loads every compiled kernel (so that no request pays a compile)."""
    global _CANCEL_FLAGS, _PROGRESS, _PIDS
    if parent_pid != os.getpid():  # a process of its own (not a thread of the service)
        _die_with_parent(parent_pid)
    _CANCEL_FLAGS, _PROGRESS, _PIDS = cancel_flags, progress, pids
    from renderer.kernels import compile_kernels, set_kernel_threads

    set_kernel_threads(kernel_threads)
    seconds = compile_kernels()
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


def _problem(status: int, title: str, detail: str, errors: list | None = None) -> dict:
    """A problem document from the service's one builder (``title`` names the kind only for
    the reader here: the builder's table decides it)."""
    from service.core.problems import problem_body

    slug = {409: "cancelled"}.get(status)
    return problem_body(status, detail, errors, slug=slug)


def _input_problem(exc: RenderInputError) -> dict:
    from service.core.problems import problem_from_input_error

    return problem_from_input_error(exc).body()


def run_task(task: RenderTask) -> dict[str, Any]:
    """Runs one render task in this process.

    Returns:
        ``{"ok": True, "body": bytes | None, "media_type": str, "written": [names],
        "parts": [(name, media type, bytes)] (outputs without an output_dir),
        "stats": {...}, "timings_ms": {"load", "render", "encode"}}`` or
        ``{"ok": False, "problem": PROBLEM, "cancelled": bool}``.
    """
    slot = task.slot
    started = time.monotonic()
    deadline = started + task.time_limit_s
    if slot is not None and _PIDS is not None:
        _PIDS[slot] = os.getpid()
        _PROGRESS[slot] = 0.0
    timed_out = False

    def cancel() -> bool:
        nonlocal timed_out
        if slot is not None and _CANCEL_FLAGS is not None and _CANCEL_FLAGS[slot]:
            timed_out = _CANCEL_FLAGS[slot] == TIMED_OUT
            return True
        if time.monotonic() > deadline:
            timed_out = True
            return True
        return False

    def progress(fraction: float) -> None:
        if slot is not None and _PROGRESS is not None:
            _PROGRESS[slot] = float(min(max(fraction, 0.0), 1.0))

    try:
        return _run(task, cancel, progress, started)
    except RenderCancelled:
        if timed_out:
            return {
                "ok": False,
                "cancelled": False,
                "problem": _problem(
                    504,
                    "Render time limit",
                    f"the render passed its time limit of {task.time_limit_s:g} s",
                ),
            }
        return {
            "ok": False,
            "cancelled": True,
            "problem": _problem(409, "Cancelled", "the job was cancelled"),
        }
    except RenderInputError as exc:
        return {
            "ok": False,
            "cancelled": False,
            "problem": _input_problem(exc),
        }
    except ImportError as exc:
        return {
            "ok": False,
            "cancelled": False,
            "problem": _problem(500, "Internal error", f"the renderer is missing: {exc}"),
        }
    except MemoryError:
        return {
            "ok": False,
            "cancelled": False,
            "problem": _problem(413, "Over a configured limit", "the render ran out of memory"),
        }
    except Exception as exc:  # a renderer bug: a 500 naming it, never a dead worker
        import logging

        logging.getLogger("service.worker").exception("render failed")
        return {
            "ok": False,
            "cancelled": False,
            "problem": _problem(500, "Internal error", f"{type(exc).__name__}: {exc}"),
        }
    finally:
        if slot is not None and _PIDS is not None:
            _PIDS[slot] = 0


def _run(task: RenderTask, cancel, progress, started: float) -> dict[str, Any]:
    from pydantic import ValidationError

    from renderer.loading import load_scene_bytes, load_scene_document
    from renderer.render import render
    from renderer.settings import RenderSettings, check_limits

    try:
        settings = RenderSettings.model_validate(task.settings)
    except ValidationError as exc:  # the service validated already; keep the contract anyway
        errors = [{"loc": ["settings", *e["loc"]], "msg": e["msg"]} for e in exc.errors()]
        return {
            "ok": False,
            "cancelled": False,
            "problem": _problem(
                422, "Invalid settings", errors[0]["msg"] if errors else "invalid", errors
            ),
        }
    limits = task.limits
    if limits is not None:
        check_limits(settings, limits)
    if task.document is not None:
        scene = load_scene_document(task.document, task.assets or None, limits)
    else:
        scene = load_scene_bytes(
            task.scene_bytes or b"", task.filename, task.assets or None, limits
        )
    if limits is not None:
        check_limits(settings, limits, scene.triangle_count)
    loaded = time.monotonic()
    if task.drake is not None and task.drake.image_type == "label":
        scene = label_scene(scene)
    result = render(
        scene,
        settings,
        limits,
        cancel=cancel,
        progress=lambda f: progress(RENDER_SHARE * f),
        threads=task.threads,
    )
    progress(RENDER_SHARE)
    rendered = time.monotonic()
    out: dict[str, Any] = {"ok": True, "body": None, "media_type": "", "written": []}
    if task.drake is not None:
        out["body"], out["media_type"] = encode_drake(result, settings, task.drake)
    elif task.output_dir is not None:
        out["written"] = write_outputs(
            result, settings, task.outputs, Path(task.output_dir), progress
        )
    elif task.outputs:
        out["parts"] = encode_outputs(result, settings, task.outputs, progress)
    else:
        from renderer.outputs import encode_format

        out["body"], out["media_type"] = encode_format(result, settings)
    progress(1.0)
    finished = time.monotonic()
    stats = dict(result.stats)
    out["stats"] = {
        "triangles": int(stats.get("triangles", 0)),
        "pixels": int(stats.get("pixels", settings.width * settings.height)),
        "warnings": list(getattr(scene, "warnings", []) or []),
    }
    out["timings_ms"] = {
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


def write_outputs(
    result: Any, settings: Any, names: list[str], directory: Path, progress: Any = None
) -> list[str]:
    """Encodes each named output and writes it atomically under ``directory``; progress
    moves from 0.9 to 1 as each is written."""
    from renderer.outputs import encode_output

    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for index, name in enumerate(names):
        data = encode_output(result, name, settings)
        tmp = directory / f".{name}.tmp"
        tmp.write_bytes(data)
        os.replace(tmp, directory / name)
        written.append(name)
        _encoded(progress, index, len(names))
    return written


def encode_outputs(
    result: Any, settings: Any, names: list[str], progress: Any = None
) -> list[tuple[str, str, bytes]]:
    """``(name, media type, bytes)`` of each named output (``POST /v1/render`` with
    ``settings.outputs``)."""
    from renderer.outputs import OUTPUT_MEDIA_TYPES, encode_output

    parts = []
    for index, name in enumerate(names):
        parts.append((name, OUTPUT_MEDIA_TYPES[name], encode_output(result, name, settings)))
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
