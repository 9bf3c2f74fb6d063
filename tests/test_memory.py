"""Memory is bounded by tiling: a 4096 × 4096 frame of a million triangles stays under 1.5 GB."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import resource, sys
from renderer.scene.native import load_native
from renderer.render import render
from renderer.settings import RenderSettings
scene = load_native({"meshes": [{"type": "sphere", "segments": 1000, "rings": 500}],
                     "camera": {"eye": [0, 0.8, 3.2], "target": [0, 0, 0]}})
result = render(scene, RenderSettings(width=4096, height=4096))
covered = int((result.triangle_ids >= 0).sum())
print(covered, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def test_4096_square_frame_of_a_million_triangles_renders_in_under_1_5_gb():
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    covered, max_rss_kb = map(int, proc.stdout.split())
    assert covered > 4096 * 4096 // 4  # the sphere fills a good part of the frame
    assert max_rss_kb * 1024 < 1.5 * 1024**3


FAULTS_SCRIPT = """
import resource, sys
from renderer.kernels import retain_freed_memory
from renderer.scene.native import load_native
from renderer.render import render
from renderer.settings import RenderSettings
retained = retain_freed_memory() if sys.argv[1] == "retain" else False
scene = load_native({"meshes": [{"type": "sphere", "segments": 64, "rings": 32}]})
settings = RenderSettings(width=1024, height=1024)
render(scene, settings)
render(scene, settings)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
render(scene, settings)
print(int(retained), resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def test_retained_memory_lets_a_repeated_frame_reuse_its_pages():
    def faults(mode: str) -> tuple[int, int]:
        proc = subprocess.run(
            [sys.executable, "-c", FAULTS_SCRIPT, mode],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
            timeout=120,
        )
        retained, count = map(int, proc.stdout.split())
        return retained, count

    retained, with_retain = faults("retain")
    if not retained:
        pytest.skip("not glibc: freed memory is the C library's business")
    _, default = faults("default")
    # A 1024² frame's buffers are ~100 MB: thousands of fresh pages each frame by default
    # (fewer with transparent huge pages), next to none once freed memory is kept.
    assert default > 1000
    assert with_retain < default // 20
