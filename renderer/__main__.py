"""Command line: ``python -m renderer SCENE -o OUT [--depth FILE] [--settings JSON|@FILE]``.

``--compare PRESET|@VARIANTS.json`` renders the scene once per settings variant (a preset
names a setting: one variant per allowed value) and writes one labelled contact sheet PNG.
``--turntable N`` and ``--frames JSON|@FILE`` render a batch into ``-o DIR`` as
``DIR/frames/NNNN/<output>`` (renderer/batch.py).

OUT's suffix picks the format (``.png`` colour, ``.exr`` RGBA + Z); ``--depth`` adds a depth
file (``.exr`` float32 Z or ``.png`` 16-bit millimetres). ``--time N`` renders N times after
``--warmup K`` untimed frames (default 1) and prints one JSON line ``{"median_ms", "min_ms",
"triangles", "pixels"}`` (rendering only: no loading, no encoding). On a terminal a render
over a second shows a progress bar on stderr (rows, then encoding); a summary line (files,
sizes, time, triangles) ends every run unless ``--quiet``. Bad input exits with 2 and one
``error:`` line per fault.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from renderer.batch import check_batch, frame_count, frame_output, scene_frame_settings
from renderer.compare import PRESETS, render_sheet, resolve_variants, variant_settings
from renderer.errors import RenderInputError, loc_path
from renderer.loading import load_scene_document, load_scene_file
from renderer.outputs import encode_output, encode_png, output_warnings
from renderer.pipeline.render import render
from renderer.settings import TURNTABLE_AXES, Limits, RenderSettings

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


def _settings_help() -> str:
    """The settings fields and their defaults, from the RenderSettings model itself."""
    import typing

    lines = ["settings (--settings JSON or @file.json; every field optional):"]
    for name, info in RenderSettings.model_fields.items():
        default = info.get_default(call_default_factory=True)
        if isinstance(default, BaseModel):
            default = default.model_dump(mode="json")
        choices = ""
        annotation = info.annotation
        for arg in (annotation, *typing.get_args(annotation)):
            if typing.get_origin(arg) is typing.Literal:
                choices = " (" + " | ".join(map(str, typing.get_args(arg))) + ")"
        shown = "null" if default is None else json.dumps(default, default=str)
        lines.append(f"  {name:<16} {shown}{choices}")
    return "\n".join(lines)


def _read_json(text: str, source: str) -> Any:
    """JSON text, or ``@path`` to a JSON file, of the option ``source``."""
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text()
        except OSError as exc:
            raise _CliError(f"{source}: cannot read {text[1:]!r}: {exc.strerror}") from None
    try:
        return json.loads(text or "{}")
    except json.JSONDecodeError as exc:
        raise _CliError(
            f"{source}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno});"
            " give JSON text or @file.json"
        ) from None


def _parse_settings(text: str, batch: dict[str, Any] | None = None) -> RenderSettings:
    """``--settings`` (JSON text, or ``@path`` to a JSON file) with a batch's fields from
    ``--frames`` / ``--turntable`` (``batch``) over it."""
    raw = _read_json(text, "--settings")
    if not isinstance(raw, dict):
        raise _CliError("--settings: must be a JSON object")
    return RenderSettings.model_validate({**raw, **(batch or {})})


def _batch_options(args: argparse.Namespace) -> dict[str, Any]:
    """``settings.frames`` / ``settings.turntable`` from the command line's options."""
    if args.frames is not None and args.turntable is not None:
        raise _CliError("--frames and --turntable: give one of them")
    if args.frames is not None:
        frames = _read_json(args.frames, "--frames")
        if not isinstance(frames, list):
            raise _CliError("--frames: must be a JSON array of settings objects")
        return {"frames": frames}
    if args.turntable is not None:
        turntable: dict[str, Any] = {"frames": args.turntable}
        if args.axis is not None:
            turntable["axis"] = args.axis
        if args.elevation is not None:
            turntable["elevation_deg"] = args.elevation
        return {"turntable": turntable}
    if args.axis is not None or args.elevation is not None:
        raise _CliError("--axis and --elevation go with --turntable N")
    return {}


def _render_batch(
    scene: Any, settings: RenderSettings, directory: Path, threads: int, bar: _Progress
) -> tuple[list[str], int, int]:
    """Every frame of a batch, its outputs written as ``DIRECTORY/frames/NNNN/<name>``
    (the service's layout); returns (files written, bytes, triangles of the last frame)."""
    count = frame_count(settings)
    written, total, triangles = [], 0, 0
    warned: list[str] = []
    for index in range(count):
        frame = scene_frame_settings(settings, index, scene)

        def rows(fraction: float, index: int = index) -> None:
            bar.rows((index + fraction) / count)

        result = render(scene, frame, threads=threads, progress=rows)
        triangles = result.stats["triangles"]
        for name in frame.outputs:
            path = directory / frame_output(index, name)
            path.parent.mkdir(parents=True, exist_ok=True)
            data = encode_output(result, name, frame)
            path.write_bytes(data)
            written.append(str(path))
            total += len(data)
        for warning in output_warnings(result, frame.outputs, frame):
            if warning not in warned:
                warned.append(warning)
                print(f"warning: {warning}", file=sys.stderr)
    return written, total, triangles


class _CliError(Exception):
    """A usage error printed as one ``error:`` line (exit status 2)."""


def _check_target(option: str, path: str) -> None:
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise _CliError(f"{option}: directory {str(Path(path).parent)!r} does not exist")


class _Progress:
    """A progress bar on stderr for renders that pass ``after_s`` on a terminal: rows done,
    then each file encoded; nothing at all when stderr is not a TTY or ``quiet``."""

    def __init__(self, enabled: bool, after_s: float = 1.0, width: int = 30):
        self.enabled = enabled
        self.after_s = after_s
        self.width = width
        self.start = time.monotonic()
        self.shown = False

    def rows(self, fraction: float) -> None:
        if self._due():
            filled = int(round(self.width * fraction))
            bar = "#" * filled + "." * (self.width - filled)
            self._write(f"rendering [{bar}] {100 * fraction:3.0f}% of rows")

    def encoding(self, name: str) -> None:
        if self._due():
            self._write(f"encoding {name}")

    def done(self) -> None:
        if self.shown:
            sys.stderr.write("\r\x1b[2K")
            sys.stderr.flush()

    def _due(self) -> bool:
        return self.enabled and time.monotonic() - self.start >= self.after_s

    def _write(self, text: str) -> None:
        self.shown = True
        sys.stderr.write("\r\x1b[2K" + text)
        sys.stderr.flush()


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB"):
        if n < 1024 or unit == "MB":
            return f"{n} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return str(n)


def _input_error_lines(exc: RenderInputError) -> list[str]:
    return [f"error: {'.'.join(map(str, loc_path(e['loc'])))}: {e['msg']}" for e in exc.errors]


class _Renderer:
    """render() in this process, or as ``tiles`` tiles in as many worker processes
    (renderer.tiles.render_tiled; the processes are started once and kept)."""

    def __init__(self, tiles: int, threads: int | None):
        cores = os.cpu_count() or 1
        self.tiles = tiles
        self.threads = threads or max(1, cores // tiles)
        self.pool = None
        if tiles > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(tiles, multiprocessing.get_context("spawn"))

    def __call__(self, scene, settings: RenderSettings, progress=None):  # noqa: ANN001, ANN204
        if self.pool is None:
            return render(scene, settings, threads=self.threads, progress=progress)
        from renderer.tiles import render_tiled

        return render_tiled(scene, settings, self.tiles, executor=self.pool, threads=self.threads)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()


def _parse_variants(text: str) -> tuple[list | None, str | None]:
    """``--compare``: a preset name, JSON text of a list, or ``@path`` to such a file."""
    if text in PRESETS:
        return None, text
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text()
        except OSError as exc:
            raise _CliError(f"--compare: cannot read {text[1:]!r}: {exc.strerror}") from None
    elif not text.lstrip().startswith("["):
        raise _CliError(
            f"--compare: {text!r} is neither a preset ({', '.join(PRESETS)}) nor a JSON list"
        )
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _CliError(
            f"--compare: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})"
        ) from None
    return raw, None


def _compare(args: argparse.Namespace, base: RenderSettings) -> int:
    """``--compare``: every variant rendered in turn, one contact sheet written to ``-o``."""
    scene_path = args.scene
    output = args.output or args.demo
    if not (scene_path or args.demo) or not output:
        raise _CliError("--compare needs SCENE (or --demo OUT) and -o SHEET.png")
    if Path(output).suffix.lower() != ".png":
        raise _CliError("--compare writes a PNG: -o must end in .png")
    _check_target("-o", output)
    if args.columns is not None and args.columns < 1:
        raise _CliError("--columns must be at least 1")
    started = time.monotonic()
    variants = variant_settings(base, resolve_variants(*_parse_variants(args.compare)))
    scene = load_scene_document(DEMO_SCENE) if args.demo else load_scene_file(scene_path)
    data = encode_png(render_sheet(scene, variants, args.columns, args.threads))
    Path(output).write_bytes(data)
    if not args.quiet:
        print(
            f"wrote {output} ({_size(len(data))}) in {time.monotonic() - started:.2f} s,"
            f" {len(variants)} variants",
            file=sys.stderr,
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m renderer",
        description=__doc__.split("\n")[0],
        epilog=_settings_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("scene", nargs="?", help=".glb, .gltf or native .json scene")
    parser.add_argument(
        "-o", "--output", help="output file: .png or .exr (its directory must exist)"
    )
    parser.add_argument("--depth", help="depth file: .exr (float32 Z) or .png (16-bit mm)")
    parser.add_argument(
        "--settings",
        default="{}",
        metavar="JSON|@FILE",
        help="render settings as JSON text, or @file.json (fields below)",
    )
    parser.add_argument(
        "--time",
        type=int,
        default=0,
        metavar="N",
        help="render N times after the warm-up frames and print timings as JSON",
    )
    parser.add_argument(
        "--warmup",
        type=int,
        default=1,
        metavar="K",
        help="--time: untimed frames rendered first (default 1)",
    )
    parser.add_argument(
        "--turntable",
        type=int,
        metavar="N",
        help="a batch of N frames orbiting the scene (settings.turntable); -o names a directory",
    )
    parser.add_argument(
        "--axis", choices=TURNTABLE_AXES, help="--turntable: the orbit's axis (default y)"
    )
    parser.add_argument(
        "--elevation",
        type=float,
        metavar="DEG",
        help="--turntable: degrees above the orbit's plane (default 30)",
    )
    parser.add_argument(
        "--frames",
        metavar="JSON|@FILE",
        help="a batch: a JSON array of settings overrides, one frame each (settings.frames);"
        " -o names a directory",
    )
    parser.add_argument("--demo", metavar="OUT", help="render the built-in demo scene to OUT")
    parser.add_argument(
        "--compare",
        metavar="PRESET|@FILE|JSON",
        help="a contact sheet PNG of variants over --settings: a preset ("
        + ", ".join(PRESETS)
        + ": one cell per value), or a JSON list of partial settings (text or @file.json)",
    )
    parser.add_argument(
        "--columns", type=int, default=None, metavar="N", help="--compare: cells per row"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="kernel threads drawing one frame, or one tile (default: all cores, or the cores"
        " divided among the tiles)",
    )
    parser.add_argument(
        "--tiles",
        type=int,
        default=1,
        metavar="N",
        help="split the frame into N tiles of rows rendered side by side by N worker"
        " processes, then stitched (the same pixels; renderer.tiles)",
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bar and no summary line"
    )
    parser.add_argument(
        "--compile-kernels",
        nargs="?",
        const=1,
        type=int,
        metavar="JOBS",
        help="compile the numba kernels into their on-disk cache (make install does, in 2"
        " processes: JOBS, default 1) and exit",
    )
    args = parser.parse_args(argv)
    if args.compile_kernels is not None:
        from renderer.kernels import compile_kernels

        if args.compile_kernels < 1:
            parser.error("--compile-kernels JOBS must be at least 1")
        seconds = compile_kernels(args.compile_kernels)
        print(f"kernels ready in {seconds:.1f} s", file=sys.stderr)
        return 0
    from renderer.kernels import retain_freed_memory

    retain_freed_memory()

    try:
        settings = _parse_settings(args.settings, _batch_options(args))
        if settings.is_batch:
            if args.compare:
                raise _CliError("--compare renders one sheet, not a batch")
            return _batch_main(parser, args, settings)
        if args.compare:
            return _compare(args, settings)
        if args.demo:
            output = args.demo
        else:
            if not args.scene or not (args.output or args.time):
                parser.error("SCENE and -o OUT (or --time N) are required")
            output = args.output
        targets = []
        if output:
            name = {".png": "color.png", ".exr": "image.exr"}.get(Path(output).suffix.lower())
            if name is None:
                parser.error(f"unknown output format {Path(output).suffix!r}: use .png or .exr")
            _check_target("--demo" if args.demo else "-o", output)
            targets.append((output, name))
        if args.depth:
            name = {".png": "depth.png", ".exr": "depth.exr"}.get(Path(args.depth).suffix.lower())
            if name is None:
                parser.error(f"unknown depth format {Path(args.depth).suffix!r}: use .png or .exr")
            _check_target("--depth", args.depth)
            targets.append((args.depth, name))
        if args.tiles < 1:
            parser.error("--tiles must be at least 1")
        if args.warmup < 0:
            parser.error("--warmup must be at least 0")
        started = time.monotonic()
        scene = load_scene_document(DEMO_SCENE) if args.demo else load_scene_file(args.scene)
        bar = _Progress(sys.stderr.isatty() and not args.quiet and not args.time)
        renderer = _Renderer(args.tiles, args.threads)
        if args.time:
            for _ in range(args.warmup):
                renderer(scene, settings)
            times = []
            for _ in range(args.time):
                t0 = time.perf_counter()
                result = renderer(scene, settings)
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
            result = renderer(scene, settings, progress=bar.rows)
        renderer.close()
        written = []
        for path, name in targets:
            bar.encoding(name)
            data = encode_output(result, name, settings)
            Path(path).write_bytes(data)
            written.append(f"{path} ({_size(len(data))})")
        bar.done()
        lost = output_warnings(result, [name for _, name in targets], settings)
        for warning in result.stats.get("warnings", []) + lost:
            print(f"warning: {warning}", file=sys.stderr)
        if written and not args.quiet:
            print(
                f"wrote {', '.join(written)} in {time.monotonic() - started:.2f} s,"
                f" {result.stats['triangles']} triangles, {settings.width}×{settings.height}",
                file=sys.stderr,
            )
    except ValidationError as exc:
        _print_validation(exc)
        return 2
    except RenderInputError as exc:
        print("\n".join(_input_error_lines(exc)), file=sys.stderr)
        return 2
    except _CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _batch_main(
    parser: argparse.ArgumentParser, args: argparse.Namespace, settings: RenderSettings
) -> int:
    """A batch: every frame rendered, its files under ``-o DIR`` as ``frames/NNNN/<name>``."""
    if not args.scene or not args.output:
        parser.error("a batch needs SCENE and -o DIR")
    if args.depth or args.time or args.demo:
        parser.error("--depth, --time and --demo render one frame, not a batch")
    directory = Path(args.output)
    if directory.exists() and not directory.is_dir():
        raise _CliError(f"-o: {args.output!r} is a file; a batch writes into a directory")
    _check_target("-o", args.output)
    check_batch(settings, Limits())  # every frame valid before any renders
    started = time.monotonic()
    scene = load_scene_file(args.scene)
    bar = _Progress(sys.stderr.isatty() and not args.quiet)
    written, size, triangles = _render_batch(scene, settings, directory, args.threads, bar)
    bar.done()
    for warning in getattr(scene, "warnings", []) or []:
        print(f"warning: {warning}", file=sys.stderr)
    if not args.quiet:
        print(
            f"wrote {frame_count(settings)} frames ({len(written)} files, {_size(size)}) under"
            f" {directory}/frames in {time.monotonic() - started:.2f} s, {triangles} triangles",
            file=sys.stderr,
        )
    return 0


def _print_validation(exc: ValidationError) -> None:
    for err in exc.errors():
        msg = str(err["msg"]).replace("Value error, ", "")
        print(
            f"error: --settings: settings.{'.'.join(map(str, err['loc']))}: {msg}",
            file=sys.stderr,
        )


if __name__ == "__main__":
    sys.exit(main())
