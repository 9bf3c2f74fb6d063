"""Command line: ``python -m renderer SCENE -o OUT [--depth FILE] [--settings JSON] [--time N]``.

OUT's suffix picks the format (``.png`` colour, ``.exr`` RGBA + Z); ``--depth`` adds a depth
file (``.exr`` float32 Z or ``.png`` 16-bit millimetres). ``--time N`` renders N times after a
warm-up and prints one JSON line ``{"median_ms", "min_ms", "triangles", "pixels"}`` (rendering
only: no loading, no encoding).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

from pydantic import ValidationError

from renderer.errors import RenderInputError
from renderer.loading import load_scene_document, load_scene_file
from renderer.outputs import encode_output
from renderer.pipeline.render import render
from renderer.settings import RenderSettings

DEMO_SCENE = {
    "meshes": [
        {"type": "plane", "size": 6, "translation": [0, -1, 0], "material": 0},
        {"type": "sphere", "radius": 1, "translation": [-1.2, 0, 0], "material": 1},
        {
            "type": "cube",
            "size": 1.4,
            "translation": [1.3, -0.3, 0],
            "material": 2,
            "rotation": [0, 0.3826834, 0, 0.9238795],
        },
    ],
    "materials": [
        {"name": "floor", "color": [0.6, 0.6, 0.6]},
        {"name": "red", "color": [0.8, 0.1, 0.1], "roughness": 0.3},
        {"name": "blue", "color": [0.1, 0.2, 0.8]},
    ],
    "lights": [
        {"type": "directional", "direction": [-0.4, -1, -0.6], "intensity": 1.2},
        {"type": "point", "position": [2, 3, 3], "intensity": 6, "color": [1, 0.9, 0.8]},
    ],
    "camera": {"eye": [0, 1.8, 6], "target": [0, -0.2, 0], "yfov_deg": 45},
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m renderer", description=__doc__.split("\n")[0])
    parser.add_argument("scene", nargs="?", help=".glb, .gltf or native .json scene")
    parser.add_argument("-o", "--output", help="output file: .png or .exr")
    parser.add_argument("--depth", help="depth file: .exr (float32 Z) or .png (16-bit mm)")
    parser.add_argument("--settings", default="{}", help="render settings as JSON text")
    parser.add_argument(
        "--time",
        type=int,
        default=0,
        metavar="N",
        help="render N times after a warm-up and print timings as JSON",
    )
    parser.add_argument("--demo", metavar="OUT", help="render the built-in demo scene to OUT")
    parser.add_argument(
        "--threads",
        type=int,
        default=os.cpu_count() or 1,
        help="kernel threads drawing one frame (default: all cores)",
    )
    parser.add_argument(
        "--compile-kernels",
        action="store_true",
        help="compile the numba kernels into their on-disk cache (make install does) and exit",
    )
    args = parser.parse_args(argv)
    if args.compile_kernels:
        from renderer.kernels import compile_kernels

        print(f"kernels ready in {compile_kernels():.1f} s", file=sys.stderr)
        return 0

    try:
        settings = RenderSettings.model_validate(json.loads(args.settings))
        if args.demo:
            scene = load_scene_document(DEMO_SCENE)
            output = args.demo
        else:
            if not args.scene or not (args.output or args.time):
                parser.error("SCENE and -o OUT (or --time N) are required")
            scene = load_scene_file(args.scene)
            output = args.output
        if args.time:
            render(scene, settings, threads=args.threads)
            times = []
            for _ in range(args.time):
                t0 = time.perf_counter()
                result = render(scene, settings, threads=args.threads)
                times.append((time.perf_counter() - t0) * 1000.0)
            print(
                json.dumps(
                    {
                        "median_ms": round(statistics.median(times), 3),
                        "min_ms": round(min(times), 3),
                        "triangles": result.stats["triangles"],
                        "pixels": result.stats["pixels"],
                    }
                )
            )
        else:
            result = render(scene, settings, threads=args.threads)
        if output:
            suffix = Path(output).suffix.lower()
            name = {".png": "color.png", ".exr": "image.exr"}.get(suffix)
            if name is None:
                parser.error(f"unknown output format {suffix!r}: use .png or .exr")
            Path(output).parent.mkdir(parents=True, exist_ok=True)
            Path(output).write_bytes(encode_output(result, name, settings))
            if args.demo:
                print(f"wrote {Path(output).resolve()}")
        if args.depth:
            suffix = Path(args.depth).suffix.lower()
            name = {".png": "depth.png", ".exr": "depth.exr"}.get(suffix)
            if name is None:
                parser.error(f"unknown depth format {suffix!r}: use .png or .exr")
            Path(args.depth).write_bytes(encode_output(result, name, settings))
        for warning in result.stats.get("warnings", []):
            print(f"warning: {warning}", file=sys.stderr)
    except ValidationError as exc:
        for err in exc.errors():
            print(
                f"error: settings.{'.'.join(map(str, err['loc']))}: {err['msg']}", file=sys.stderr
            )
        return 2
    except RenderInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (OSError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
