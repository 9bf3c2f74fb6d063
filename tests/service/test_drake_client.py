"""Drake's real client: pydrake's ``RenderEngineGltfClient`` rendering through the service,
compared with Drake's own VTK renderer (``RenderEngineVtk``) for the same scene and camera
(see drake_render.py: off-centre intrinsics, fx ≠ fy, a box and a sphere).

Depth must agree to float precision wherever VTK sees a surface and be +inf exactly where VTK
sees nothing; with a depth range that cuts both objects the 0 / +inf sentinels must match;
labels must agree on every object pixel (the background is Drake's "don't care", as the
protocol asks). Skipped where pydrake is missing or VTK cannot start (no EGL).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tests.service.conftest import ROOT


def _render(engine: str, tmp_path, url: str = "") -> dict[str, np.ndarray] | str:
    out = tmp_path / f"{engine}.npz"
    result = subprocess.run(
        [sys.executable, "-m", "tests.service.drake_render", engine, str(out), url],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    if result.returncode != 0:
        return result.stderr[-1500:] or f"exit code {result.returncode}"
    with np.load(out) as data:
        return {name: data[name] for name in data.files}


def test_pydrake_client_matches_vtk(service, tmp_path):
    pytest.importorskip("pydrake")
    vtk = _render("vtk", tmp_path)
    if isinstance(vtk, str):
        pytest.skip(f"Drake's VTK renderer cannot start here: {vtk}")
    ours = _render("gltf", tmp_path, service.url)
    assert not isinstance(ours, str), ours
    seen = np.isfinite(vtk["depth_wide"])
    assert 0.2 < seen.mean() < 0.9  # both objects and background are in view
    assert (np.isfinite(ours["depth_wide"]) == seen).all()
    np.testing.assert_allclose(ours["depth_wide"][seen], vtk["depth_wide"][seen], atol=1e-4)
    assert (ours["label"][seen] == vtk["label"][seen]).all()
    assert set(np.unique(ours["label"][seen]).tolist()) == {5, 305}
    assert (ours["color"][seen][:, 3] == 255).all()
    # the cut range: 0 below min_depth (sphere front), +inf beyond max_depth (the box)
    cut, vtk_cut = ours["depth_cut"], vtk["depth_cut"]
    assert (vtk_cut == 0).sum() > 50 and (np.isinf(vtk_cut) & seen).sum() > 50
    assert ((cut == 0) == (vtk_cut == 0)).mean() > 0.995  # pixels on the 1.8 m boundary may differ
    assert (np.isinf(cut) == np.isinf(vtk_cut)).mean() > 0.995
    inside = np.isfinite(cut) & np.isfinite(vtk_cut) & (cut > 0) & (vtk_cut > 0)
    np.testing.assert_allclose(cut[inside], vtk_cut[inside], atol=1e-4)
