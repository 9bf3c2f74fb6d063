"""Times loading ReciprocatingSaw.glb re-encoded with Draco and with meshopt (decoding included)
beside the uncompressed original, interleaved in one run.

Usage: python bench/bench_gltf_compressed.py [SAMPLES_DIR] [-n RUNS]
The compressed files are made once into bench/out/ by gltf-transform (node, from npm:
``npx --yes @gltf-transform/cli@4.5.1 draco|meshopt IN OUT``; ``GLTF_TRANSFORM`` overrides
the command, e.g. an installed ``gltf-transform``). Prints one JSON line per file
{"file", "bytes", "median_ms", "min_ms", "triangles"} (the Draco file also
"decoder_median_ms", "decoder_min_ms": DracoPy's decode of every primitive alone, timed in the
same rounds, so the rest of its load is ours); exits 0 with a message when the samples folder
is absent. The target is at most 200 ms for each compressed file.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from renderer.scene.gltf import load_gltf  # noqa: E402
from renderer.scene.gltf.container import parse_container  # noqa: E402

MODEL = "ReciprocatingSaw/glTF-Binary/ReciprocatingSaw.glb"
GLTF_TRANSFORM = "npx --yes @gltf-transform/cli@4.5.1"


def encoded(source: Path, method: str) -> Path:
    """bench/out/ReciprocatingSaw_METHOD.glb, made by gltf-transform when missing."""
    target = REPO / "bench" / "out" / f"{source.stem}_{method}.glb"
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        command = shlex.split(os.environ.get("GLTF_TRANSFORM", GLTF_TRANSFORM))
        subprocess.run([*command, method, str(source), str(target)], check=True)
    return target


def draco_blobs(glb: bytes) -> list[bytes]:
    """The KHR_draco_mesh_compression bufferViews of every primitive of a GLB."""
    container = parse_container(glb)
    doc, binary = container.document, container.binary_chunk or b""
    blobs = []
    for mesh in doc.get("meshes", []):
        for primitive in mesh["primitives"]:
            ext = primitive.get("extensions", {}).get("KHR_draco_mesh_compression")
            if ext is not None:
                view = doc["bufferViews"][ext["bufferView"]]
                start = view.get("byteOffset", 0)
                blobs.append(binary[start : start + view["byteLength"]])
    return blobs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("samples", nargs="?", default=str(REPO / "../shared/gltf-samples"))
    parser.add_argument("-n", "--runs", type=int, default=10)
    args = parser.parse_args()
    source = Path(args.samples) / MODEL
    if not source.exists():
        print(f"skipped: {source} is not here (pass the gltf-samples folder)")
        return 0
    files = {"original": source}
    files.update({m: encoded(source, m) for m in ("draco", "meshopt")})
    data = {name: path.read_bytes() for name, path in files.items()}
    times: dict[str, list[float]] = {name: [] for name in files}
    scenes = {name: load_gltf(blob) for name, blob in data.items()}  # warm-up: imports
    import DracoPy

    draco = draco_blobs(data["draco"])
    decoder: list[float] = []
    for _ in range(args.runs):
        for name, blob in data.items():  # interleaved: the machine's load hits all alike
            start = time.perf_counter()
            load_gltf(blob)
            times[name].append((time.perf_counter() - start) * 1000)
        start = time.perf_counter()
        for blob in draco:
            DracoPy.decode(blob)
        decoder.append((time.perf_counter() - start) * 1000)
    for name, path in files.items():
        print(
            json.dumps(
                {
                    "file": path.name,
                    "bytes": len(data[name]),
                    "median_ms": round(statistics.median(times[name]), 1),
                    "min_ms": round(min(times[name]), 1),
                    "triangles": scenes[name].triangle_count,
                    **(
                        {
                            "decoder_median_ms": round(statistics.median(decoder), 1),
                            "decoder_min_ms": round(min(decoder), 1),
                            "primitives": len(draco),
                        }
                        if name == "draco"
                        else {}
                    ),
                }
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
