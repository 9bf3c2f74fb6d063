"""Which implementation runs the hot stages: compiled numba kernels or the numpy reference.

Both implementations compute the same thing. The numba kernels (``@njit(cache=True)``, bands
or tiles in ``prange``) are what a render uses by default; the numpy code is the readable
reference the tests compare them against (identical triangle ids, coverage and depth; colour
within 1e-5). Select one with the ``RENDER_KERNELS`` environment variable or a ``kernels``
argument; ``render()`` holds its choice in a context variable for the stages it calls
(:func:`using_kernels`), so every stage of one render uses the same implementation.

Threads: numba's thread pool uses every core unless :func:`set_kernel_threads` says otherwise
(the service gives each of its N worker processes its share of the cores). The threading layer
is Intel TBB's (the ``tbb`` package, numba's first choice; :data:`THREADING_LAYER`), where its
library loads, else numba's ``workqueue``. TBB's pool threads wait for the next parallel region
a moment before they sleep, so a frame's dozen regions each start at once: small_scene at 256²
on two threads, 1.85 against 3.3 ms a frame with workqueue, whose threads sleep between
regions and are woken for each (BENCHMARKS.md, "The threading layer"). Both are fork-safe (the
service's workers fork from a server that ran the kernels); GNU OpenMP, as fast, is not. One
render's kernels run at a time per process: ``render()`` holds :data:`KERNEL_LOCK` (workqueue
runs one parallel region at a time; renders from several threads of one process take turns
instead of aborting). ``NUMBA_THREADING_LAYER`` still overrides the choice.

Serial twins: every parallel kernel has one (:class:`KernelTwins`, the same code compiled
without ``parallel=True``). A parallel region costs 13-25 µs to launch even on one thread (the
calling thread hands the loop to a pool thread and sleeps until it is done), and on a loaded
machine each hand-over waits for the scheduler. A render with one kernel thread (the
service's default: cores ÷ workers) or a small frame runs every twin (:func:`prefers_serial`);
otherwise the vertex and triangle-setup kernels run theirs when they get at most
:data:`SERIAL_ITEMS` vertices or triangles, and the per-pixel kernels run in parallel.
"""

from __future__ import annotations

import os
import sys
import types
import warnings
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from threading import RLock
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from renderer.kernel_cache import drop_stale_kernel_caches

if TYPE_CHECKING:
    from multiprocessing.sharedctypes import SynchronizedArray

TBB_LIBRARY = "libtbb.so.12"
"""The TBB runtime numba's ``tbb`` layer links against (interface 12060 or newer)."""


def _load_tbb() -> bool:
    """Whether TBB's library is loaded (for numba's ``tbb`` layer): found by the dynamic
    loader, or where pip puts the ``tbb`` package's library, ``lib/`` under the environment's
    prefix (a virtual environment's is on no loader path). Loaded once, globally, numba's own
    ``dlopen`` of the soname finds it."""
    import ctypes

    for path in (TBB_LIBRARY, os.path.join(sys.prefix, "lib", TBB_LIBRARY)):
        try:
            library = ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
            if int(library.TBB_runtime_interface_version()) >= 12060:
                return True
        except (OSError, AttributeError):
            continue  # not there, or too old: the next place
    return False


THREADING_LAYER = os.environ.get("NUMBA_THREADING_LAYER", "")
"""The threading layer numba uses in this process: ``tbb``, else ``workqueue`` (or what
``NUMBA_THREADING_LAYER`` names: a spawned child inherits its parent's choice)."""
if THREADING_LAYER not in ("", "workqueue", "omp"):
    _load_tbb()  # tbb, or a choice numba may meet with it: numba must find its library
elif not THREADING_LAYER:
    # Set before numba is imported (it reads the variable then), so that importing the
    # renderer, as the service's API process does for its models, does not import numba.
    THREADING_LAYER = "tbb" if _load_tbb() else "workqueue"
    if "numba" in sys.modules:
        sys.modules["numba"].config.THREADING_LAYER = THREADING_LAYER
    else:
        os.environ["NUMBA_THREADING_LAYER"] = THREADING_LAYER
drop_stale_kernel_caches()  # before any kernel module loads its cache (renderer.kernel_cache)
KERNEL_LOCK = RLock()
"""Held by a render while its kernels run: one parallel region at a time per process."""

Kernels = Literal["numba", "numpy"]
KERNELS: tuple[str, ...] = get_args(Kernels)
"""The implementations, the default first."""
KERNELS_ENV = "RENDER_KERNELS"
_ACTIVE: ContextVar[str | None] = ContextVar("renderer_kernels", default=None)
_SERIAL: ContextVar[bool | None] = ContextVar("renderer_serial_kernels", default=None)

SERIAL_FRAME_PIXELS = 128 * 128 if THREADING_LAYER == "tbb" else 256 * 256
"""Frames of at most this many (supersampled) pixels run every kernel serially. With TBB,
small_scene on two threads, serial twins against parallel kernels (medians of 200): 0.52
against 0.62 ms at 64², 1.02 against 1.00 at 128², 2.7 against 1.85 at 256², 9.8 against 5.6
at 512². With workqueue, whose regions wait for sleeping threads: at 256², load 2, 3.5 against
4.4 ms, minimums of 150; gouraud 10.0 against 14.7; and still ahead at 512²."""
SERIAL_ITEMS = 1 << 13
"""Vertex and triangle-setup kernels given at most this many items run serially (a few µs
of work, against the 13-25 µs of a parallel launch)."""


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


def kernel_input(a: np.ndarray, dtype: type, *, shared: bool = False) -> np.ndarray:
    """``a`` as a C-contiguous read-only array of ``dtype`` (a copy only where needed).

    numba compiles a kernel once per argument type, and read-only (a broadcast, a view of
    one) and writable arrays are different types: inputs of mixed provenance pass through
    here so that every call shares one compiled specialization, the one
    :func:`compile_kernels` loads.

    ``shared``: a last axis that is a broadcast (one value for every point) is passed as
    length 1 instead of copied out; the kernels read such an axis with a step of 0.
    """
    if shared and a.ndim and a.shape[-1] > 1 and a.strides[-1] == 0:
        a = a[..., :1]
    view = np.ascontiguousarray(a, dtype).view()
    view.flags.writeable = False
    return view


RETAINED_FREE_BYTES = 512 << 20
"""Freed memory a render process keeps for its next frame (see :func:`retain_freed_memory`)."""


def retain_freed_memory(max_retained_bytes: int = RETAINED_FREE_BYTES) -> bool:
    """Keeps the memory a frame frees for the next frame instead of returning it to the OS.

    glibc's malloc maps every block over 128 KiB-32 MiB (the frame buffers, the visibility
    buffer, the shading outputs) with its own ``mmap`` and unmaps it on free, so each frame
    page-faults all of them afresh and the kernel zeroes every page: on this 2-core machine
    a quarter of a 1920×1080 textured frame's CPU time (``perf``: ``clear_page_erms``). Here
    every block comes from malloc's heap (``M_MMAP_MAX`` 0) and up to ``max_retained_bytes``
    freed at its top stay mapped (``M_TRIM_THRESHOLD``): a process's resident memory stays
    near its largest frame's peak, bounded by the same limits. A no-op (False) where the C
    library is not glibc. Called once by the processes that render many frames: the CLI and
    every service worker.
    """
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_max = -1, -4
    return bool(mallopt(m_mmap_max, 0)) and bool(mallopt(m_trim_threshold, max_retained_bytes))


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
    if max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)) == previous:
        yield  # already so (every render of a service worker): nothing to set and reset
        return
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


class KernelTwins:
    """A parallel numba kernel and its serial twin: the same function compiled without
    ``parallel=True`` (``prange`` is ``range`` there), cached on disk under its own name.

    The twin is compiled without numba's runtime (``_nrt=False``: no reference counts) unless
    ``allocates`` (the kernel makes arrays, which need it). In a kernel called from Python
    every array carries its reference count, and each array passed to an inlined helper in a
    loop is counted up and down around it (two atomic operations each, which numba's pruning
    leaves in place across the helper's branches); the parallel kernel's loop body gets
    arrays without counts. setup_keep_kernel, 364 triangles on one thread: 51 µs with
    counts, 6 µs without, 25 µs parallel. The values are the same: only memory management
    differs, and a kernel that does not allocate has none.

    Calling it runs the serial twin inside a :func:`serial_kernels` (True) block, the parallel
    kernel inside a (False) one, and outside both the serial twin when argument ``items_arg``
    (if given) has at most :data:`SERIAL_ITEMS` rows; both compute the same values (the loops
    are over independent items). ``large_arg``: a kernel whose serial twin is slow on much
    work runs the parallel kernel whenever that argument has more than :data:`SERIAL_ITEMS`
    rows, in a serial block too (on one thread: the same work, without the twin's cost).
    Other attributes (``signatures``, ``py_func``) are the parallel kernel's.
    """

    def __init__(
        self,
        kernel: Callable,
        items_arg: int | None = None,
        large_arg: int | None = None,
        allocates: bool = False,
    ):
        self.parallel = kernel
        self.serial = _serial_twin(kernel, allocates)
        self.allocates = allocates
        self.items_arg = items_arg
        self.large_arg = large_arg
        self.__doc__ = kernel.py_func.__doc__

    def pick(self, args: tuple) -> Callable:
        """The dispatcher a call with ``args`` runs."""
        if self.large_arg is not None and len(args[self.large_arg]) > SERIAL_ITEMS:  # type: ignore[arg-type]
            return self.parallel
        serial = _SERIAL.get()
        if serial is None and self.items_arg is not None:
            serial = len(args[self.items_arg]) <= SERIAL_ITEMS  # type: ignore[arg-type]
        return self.serial if serial else self.parallel

    def __call__(self, *args: object) -> object:
        chosen = self.pick(args)
        if chosen is self.parallel or self.allocates:
            return chosen(*args)
        try:
            return chosen(*args)
        except Exception as error:
            from numba.core.errors import NumbaError

            if not isinstance(error, NumbaError):
                raise
            # A kernel that allocates but is not named so in with_serial_twins: its twin
            # cannot compile without the runtime; compile it with it (and say so).
            self.serial, self.allocates = _serial_twin(self.parallel, True), True
            warnings.warn(
                f"{self.parallel.py_func.__name__} allocates arrays: name it in "
                "with_serial_twins(allocating=...) (its serial twin needs numba's runtime)",
                RuntimeWarning,
                stacklevel=2,
            )
            return self.serial(*args)

    def __getattr__(self, name: str) -> object:
        return getattr(self.parallel, name)


def _serial_twin(kernel: Callable, allocates: bool) -> Callable:
    """The serial twin of a parallel numba kernel (see :class:`KernelTwins`): compiled
    without numba's runtime unless it ``allocates``, cached under its own name."""
    import numba

    py = kernel.py_func
    suffix = "_serial" if allocates else "_serial_uncounted"  # numba's cache file name
    twin = types.FunctionType(
        py.__code__, py.__globals__, py.__name__ + suffix, py.__defaults__, py.__closure__
    )
    twin.__qualname__ = py.__qualname__ + suffix
    twin.__module__, twin.__doc__ = py.__module__, py.__doc__
    options = {k: v for k, v in kernel.targetoptions.items() if k not in ("parallel", "nopython")}
    if not allocates:
        options["_nrt"] = False
    return numba.njit(cache=True, **options)(twin)


def with_serial_twins(
    namespace: dict,
    items_arg: dict[str, int] | None = None,
    large_arg: dict[str, int] | None = None,
    allocating: Collection[str] = (),
) -> None:
    """Replaces every parallel numba kernel in a kernel module's namespace (``globals()``,
    called at the module's end) by its :class:`KernelTwins`; ``items_arg`` names the kernels
    whose work is counted by one argument (its index): vertices or triangles; ``large_arg``
    the kernels whose serial twin is not used on more than SERIAL_ITEMS rows of that
    argument; ``allocating`` the kernels that make arrays (their twins keep numba's runtime;
    see KernelTwins)."""
    from numba.core.registry import CPUDispatcher

    for name, value in list(namespace.items()):
        if isinstance(value, CPUDispatcher) and value.targetoptions.get("parallel"):
            namespace[name] = KernelTwins(
                value,
                (items_arg or {}).get(name),
                (large_arg or {}).get(name),
                allocates=name in allocating,
            )


def prefers_serial(pixels: int, threads: int | None = None, *, shadows: bool = False) -> bool:
    """Whether a frame of ``pixels`` (supersampled) pixels drawn with ``threads`` kernel
    threads (None: the process's setting) should run every kernel's serial twin: with one
    thread always, and with at most :data:`SERIAL_FRAME_PIXELS` pixels unless it draws shadow
    maps (1024² depth maps each). An enclosing :func:`serial_kernels` block's choice wins."""
    chosen = _SERIAL.get()
    if chosen is not None:
        return chosen
    if pixels <= SERIAL_FRAME_PIXELS and not shadows:
        return True
    import numba

    return (numba.get_num_threads() if threads is None else threads) <= 1


@contextmanager
def serial_kernels(serial: bool | None) -> Iterator[None]:
    """Runs the block's kernels serially (True), in parallel (False) or as chosen outside
    (None)."""
    if serial is None:
        yield
        return
    token = _SERIAL.set(serial)
    try:
        yield
    finally:
        _SERIAL.reset(token)


@dataclass(frozen=True)
class WarmUpStep:
    """One render of :func:`compile_kernels`'s warm-up.

    ``stand_in``: for a render that shades through the fused kernel
    (``renderer.shading.fused_kernels.shade_kernel``, by far the longest compile), the same
    render shaded by the stage kernels (Gouraud) instead: it compiles the step's other kernels
    (visibility, rasterizer, shadow maps, texture sampling) without waiting for that one
    (:func:`_compile_in_processes`). None for a render that does not use the fused kernel.
    """

    call: Callable[[], object]
    stand_in: Callable[[], object] | None = None
    serial: bool = False
    """It runs the serial twins (a :func:`serial_kernels` (True) block)."""


def _warm_up_steps() -> list[WarmUpStep]:
    """The renders :func:`compile_kernels` runs, in order: a tiny scene through each shading
    mode, texture filter and visibility mode, once with the parallel kernels and once with
    their serial twins."""
    import base64
    import io
    from dataclasses import replace
    from functools import partial
    from typing import get_args

    from PIL import Image

    from renderer.outputs import color_to_rgba8, tone_mapped
    from renderer.pipeline.render import render
    from renderer.scene.model import Clearcoat, Sheen
    from renderer.scene.native import load_native
    from renderer.settings import RenderSettings, Shading, TextureFilter, Visibility
    from renderer.shading.fused import FUSED_MODES

    checker = (np.indices((8, 8)).sum(axis=0) % 2 * 255).astype(np.uint8)
    png = io.BytesIO()
    Image.fromarray(np.stack([checker] * 3, axis=-1)).save(png, format="PNG")
    texture = {"image": base64.b64encode(png.getvalue()).decode("ascii")}
    doc = {
        "meshes": [
            {"type": "plane", "size": 4, "translation": [0, -1, 0], "material": 0},
            {"type": "sphere", "segments": 8, "rings": 4, "material": 1},
            {"type": "cube", "size": 0.5, "translation": [0.8, 0, 0.5], "material": 2},
            {"type": "cube", "size": 0.4, "translation": [-0.8, 0, 0.5], "material": 3},
        ],
        "materials": [
            {"textures": {"base_color": texture, "normal": texture}},
            {"color": [0.8, 0.2, 0.2, 1]},
            {"color": [0.2, 0.2, 0.8, 0.5], "alpha_mode": "blend"},
            {"kt": 0.5, "ior": 1.3},
        ],
        "lights": [
            {"type": "directional", "direction": [-1, -1, -1]},
            {"type": "point", "position": [1, 2, 2], "intensity": 5},
            {"type": "spot", "position": [0, 3, 0], "direction": [0, -1, 0]},
        ],
        "camera": {"eye": [0.5, 1.0, 3.0], "target": [0, 0, 0]},
    }
    scene = load_native(doc)
    variants: list[dict] = [{"shading": mode} for mode in get_args(Shading)]
    variants += [{"texture_filter": f} for f in get_args(TextureFilter)]
    variants += [{"visibility": v} for v in get_args(Visibility) if v != "zbuffer"]
    # a 16² shadow map runs the same kernels as the default 1024² (its side is a runtime value)
    # in a 60th of the time: each worker start runs these
    shadows = {"shadows": True, "shadow_map_size": 16}
    variants += [{"rasterizer": "sweep_line"}, {"samples": 4, **shadows}]
    ortho = {"eye": [0, 0, 3], "target": [0, 0, 0], "projection": "orthographic", "ymag": 2}
    variants += [{"camera": ortho}, {"camera": ortho, "visibility": "bsp"}]
    variants += [{"outlines": {"width_px": 3}}, {"shading": "toon", "toon": {"specular": True}}]
    projector = {"image": texture["image"], "camera": {"eye": [0, 2, 3], "target": [0, 0, 0]}}
    variants += [{"projectors": [projector]}]
    variants += [{"reflectance": "pbr", "shading": mode} for mode in ("phong", "gouraud", "flat")]
    variants += [{"reflectance": "pbr", "samples": 4, **shadows}]
    # KHR_materials_clearcoat / _sheen over the PBR base (renderer.shading.layers)
    coat, sheen = Clearcoat(factor=1.0, roughness=0.3), Sheen(np.full(3, 0.5, np.float32), 0.5)
    layered = replace(
        scene, materials=[replace(m, clearcoat=coat, sheen=sheen) for m in scene.materials]
    )

    def in_mode(serial: bool, call: Callable[[], object]) -> None:
        with serial_kernels(serial):
            call()

    def outputs() -> None:
        result = render(scene, RenderSettings(width=16, height=16, shading="flat"), kernels="numba")
        for space in ("srgb", "linear"):
            color_to_rgba8(result.color, space, kernels="numba")
        tone_mapped(result.color, 1.0, "aces")

    def gouraud(settings: RenderSettings) -> RenderSettings:
        return settings.model_copy(update={"shading": "gouraud"})

    steps: list[WarmUpStep] = []
    for serial in (False, True):

        def add(
            call: Callable[[], object],
            stand_in: Callable[[], object] | None,
            serial: bool = serial,
        ) -> None:
            steps.append(
                WarmUpStep(
                    partial(in_mode, serial, call),
                    None if stand_in is None else partial(in_mode, serial, stand_in),
                    serial,
                )
            )

        layers = RenderSettings(width=16, height=16, reflectance="pbr")
        add(partial(render, layered, layers, kernels="numba"), None)
        for extra in variants:
            settings = RenderSettings(width=16, height=16, **extra)
            stand_in = None
            if settings.shading in FUSED_MODES and not settings.projectors:
                stand_in = partial(render, scene, gouraud(settings), kernels="numba")
            add(partial(render, scene, settings, kernels="numba"), stand_in)
        tile = RenderSettings(width=16, height=16)
        add(
            partial(render, scene, tile, kernels="numba", rows=(3, 11)),
            partial(render, scene, gouraud(tile), kernels="numba", rows=(3, 11)),
        )
        add(outputs, None)
    return steps


def compile_kernels(jobs: int = 1) -> float:
    """Compiles (or loads from numba's on-disk cache) every kernel a render can use, by
    running :func:`_warm_up_steps` (a tiny scene through each shading mode, texture filter
    and visibility mode, with the parallel kernels and with their serial twins).

    The service's workers call it on start and ``make install`` calls it once (in 2
    processes), so that no request pays a compile.

    ``jobs`` > 1 (``python -m renderer --compile-kernels 2``) compiles a cold cache in that many
    processes first (:func:`_compile_in_processes`), then runs every step here, loading what
    they saved (and compiling anything they did not).

    Returns:
        Seconds it took (milliseconds when the cache is warm, seconds per kernel when cold).
    """
    import time

    start = time.perf_counter()
    if jobs > 1:
        _compile_in_processes(jobs)
    for step in _warm_up_steps():
        step.call()
    return time.perf_counter() - start


def _compile_in_processes(jobs: int) -> None:
    """Runs :func:`_warm_up_steps` shared between ``jobs`` processes, each compiling into
    numba's on-disk cache.

    The work is two lists (:func:`_compile_phases`), the steps with the parallel kernels and
    then those with their serial twins, each in the order: the steps that shade through the
    fused kernel, then, reversed, the other steps and the fused steps' stand-ins
    (:class:`WarmUpStep`). The first process takes steps from a list's front (the fused
    kernel, the longest compile, first) and the others from its back, until they meet; then
    the next list. So the processes finish together however the compile times fall, and
    in the serial list they compile different twins at a time. A process starts the serial
    list while the other may still run its last parallel step, so a twin can be the first to
    compile a helper: one compiled without numba's runtime compiles the helpers it calls the
    same way, and a twin whose helpers allocate must be named in ``with_serial_twins(...,
    allocating=...)`` whatever the order.

    numba does not guard its cache against two processes: each function's index file maps a
    signature to a data file numbered when it is saved, and two processes saving different
    signatures of one function at once can leave the index naming the other's data (a wrong
    kernel loaded later). So here every compile of a cached function holds an exclusive lock
    (``fcntl.flock``) on a file of its own for the whole compile and save
    (:func:`_locked_compiles`): one process at a time compiles a given function, and the other
    then finds it in the cache instead of compiling it again. The call graph of the kernels has
    no cycles, so two processes never wait for each other. Where numba's internals differ from
    what this reads, it compiles in this process alone.
    """
    import multiprocessing
    import tempfile

    from numba.core.dispatcher import Dispatcher

    if not hasattr(Dispatcher, "compile") or _cache_index_path(_probe_dispatcher()) is None:
        return
    with tempfile.TemporaryDirectory(prefix="renderer-compile-") as lock_dir:
        context = multiprocessing.get_context("spawn")
        # per list, the next step from the front and one past the next from the back
        bounds = context.Array(
            "q", [n for p in _compile_phases(_warm_up_steps()) for n in (0, len(p))]
        )
        processes = [
            context.Process(target=_compile_share, args=(i, lock_dir, bounds)) for i in range(jobs)
        ]
        for p in processes:
            p.start()
        for p in processes:
            p.join()
        failed = [p.exitcode for p in processes if p.exitcode]
        if failed:
            raise RuntimeError(f"compiling the kernels failed in a process (exit {failed[0]})")


def _compile_phases(steps: list[WarmUpStep]) -> list[list[Callable[[], object]]]:
    """The renders :func:`_compile_in_processes` shares out: a list of the steps with the
    parallel kernels and one with their serial twins, each the steps that use the fused
    kernel, then, reversed, the other steps and the fused steps' stand-ins."""
    phases = []
    for serial in (False, True):
        mine = [step for step in steps if step.serial == serial]
        fused = [step for step in mine if step.stand_in is not None]
        rest = [step.call for step in mine if step.stand_in is None]
        rest += [step.stand_in for step in fused[::-1] if step.stand_in is not None]
        phases.append([step.call for step in fused] + rest[::-1])
    return phases


def _compile_share(index: int, lock_dir: str, bounds: SynchronizedArray[int]) -> None:
    """Process ``index`` of :func:`_compile_in_processes`: steps from the front of each list
    of :func:`_compile_phases` (the first process) or its back (the others) while any are
    left, compiles locked. ``bounds``: shared int64, per list the next step from the front and
    one past the next from the back."""
    phases = _compile_phases(_warm_up_steps())
    with _locked_compiles(lock_dir):
        for j, calls in enumerate(phases):
            while True:
                with bounds.get_lock():
                    front, back = bounds[2 * j], bounds[2 * j + 1]
                    if front >= back:
                        break
                    if index == 0:
                        bounds[2 * j] = front + 1
                        call = calls[front]
                    else:
                        bounds[2 * j + 1] = back - 1
                        call = calls[back - 1]
                call()


def _probe_dispatcher() -> object:
    from renderer.pipeline import vertex_kernels

    return vertex_kernels.to_clip_kernel.parallel


def _cache_index_path(dispatcher: object) -> str | None:
    """The path of a cached numba dispatcher's index file (None: not cached, or numba's
    internals are not the ones this reads)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    path = getattr(cache_file, "_index_path", None)
    return path if isinstance(path, str) else None


@contextmanager
def _locked_compiles(lock_dir: str) -> Iterator[None]:
    """In the block, every ``Dispatcher.compile`` of a cached function holds an exclusive
    ``flock`` on ``lock_dir``/<hash of its index path>.lock (see :func:`_compile_in_processes`)."""
    import fcntl
    import hashlib

    from numba.core.dispatcher import Dispatcher

    original = Dispatcher.compile

    def compile_locked(self: Dispatcher, sig: object) -> object:
        index = _cache_index_path(self)
        if index is None:
            return original(self, sig)
        name = hashlib.sha1(index.encode()).hexdigest()
        with open(os.path.join(lock_dir, name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                return original(self, sig)
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    Dispatcher.compile = compile_locked  # type: ignore[method-assign]
    try:
        yield
    finally:
        Dispatcher.compile = original  # type: ignore[method-assign]
