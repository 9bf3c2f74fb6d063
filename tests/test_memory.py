"""Memory is bounded by tiling: a 4096 × 4096 frame of a million triangles stays under 1.5 GB."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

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
