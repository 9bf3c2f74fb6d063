"""Serial twins against their parallel kernels, kernel by kernel, on one frame's own arguments.

Renders a scene once with every kernel call recorded (``renderer.kernels.KernelTwins``: the
arguments of each call, copied with their memory layout), then times each recorded call alone
``--repeats`` times (fresh copies of its arguments for every call, outside the timing) with the
serial twin and with the parallel kernel on one numba thread, and prints a Markdown table of
the minimums in µs. The twins run without numba's runtime unless their kernel allocates
(README "Compiling", KernelTwins): this is where that shows.

usage: python bench/bench_twins.py [SCENE.glb] [--size N] [--settings JSON] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from renderer.kernels import KernelTwins, retain_freed_memory, serial_kernels  # noqa: E402


def recorded_calls(scene_path: Path, settings: dict) -> list[tuple[KernelTwins, list]]:
    """Every twin kernel call of one render of the scene (after two warm-up renders), with
    copies of its arguments."""
    import renderer.kernels as kernels
    from renderer.loading import load_scene_file
    from renderer.render import render
    from renderer.settings import RenderSettings

    scene = load_scene_file(scene_path)
    render_settings = RenderSettings(**settings)
    for _ in range(2):
        render(scene, render_settings, threads=1)
    calls: list[tuple[KernelTwins, list]] = []
    original = kernels.KernelTwins.__call__

    def record(self: KernelTwins, *args: object) -> object:
        calls.append((self, [_copy(a) for a in args]))
        return original(self, *args)

    kernels.KernelTwins.__call__ = record  # type: ignore[method-assign]
    try:
        render(scene, render_settings, threads=1)
    finally:
        kernels.KernelTwins.__call__ = original  # type: ignore[method-assign]
    return calls


def _copy(a: object) -> object:
    if not isinstance(a, np.ndarray):
        return a
    out = a.copy(order="K")  # the same layout (a transposed view stays transposed)
    out.flags.writeable = a.flags.writeable
    return out


def best_us(kernel: object, args: list, repeats: int) -> float:
    """The fastest of ``repeats`` calls, µs, each on fresh copies of the arguments."""
    times = []
    for _ in range(repeats + 1):
        fresh = [_copy(a) for a in args]
        start = time.perf_counter()
        kernel(*fresh)  # type: ignore[operator]
        times.append(time.perf_counter() - start)
    return min(times[1:]) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", nargs="?", default=str(ROOT / "bench" / "scenes" / "small_scene.glb"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--settings", default="{}", help="RenderSettings fields as JSON")
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    import numba

    retain_freed_memory()
    settings = {
        "width": args.size,
        "height": args.size,
        "shading": "phong",
        "cull_backfaces": True,
        "reflectance": "phong",
        "tone_mapping": "none",
        **json.loads(args.settings),
    }
    with serial_kernels(True):
        calls = recorded_calls(Path(args.scene), settings)
    numba.set_num_threads(1)
    print(f"{Path(args.scene).name} at {args.size}², {json.dumps(settings)}, one thread")
    print("| kernel | serial twin µs | parallel kernel µs | twin compiled with the runtime |")
    print("| --- | ---: | ---: | --- |")
    for twins, call_args in calls:
        serial = best_us(twins.serial, call_args, args.repeats)
        parallel = best_us(twins.parallel, call_args, args.repeats)
        name = twins.parallel.py_func.__name__
        runtime = "yes (allocates)" if twins.allocates else "no"
        print(f"| {name} | {serial:.1f} | {parallel:.1f} | {runtime} |")


if __name__ == "__main__":
    main()
