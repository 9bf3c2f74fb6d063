"""Wireframe lines against their analytic coverage: width in output pixels at any ``samples``,
anti-aliased (the area of each pixel a line of width w covers), unbroken on diagonals, a line
colour, and hidden-line removal as an option.

Geometry: an orthographic camera at the origin looking down −Z with ymag 1.25 on a 100×100
frame: 40 pixels per unit, world (x, y) at pixel (50 + 40 x, 50 − 40 y).
"""

from __future__ import annotations

import numpy as np
import pytest

from renderer.render import render
from renderer.scene.model import Material
from renderer.settings import RenderSettings
from tests.helpers import camera_at_origin, mesh_scene

ORTHO = camera_at_origin(projection="orthographic", ymag=1.25)
WHITE = [1.0, 1.0, 1.0, 1.0]


def world_x(screen_x: float) -> float:
    return (screen_x - 50.0) / 40.0


def area_covered(x0: float, width: float, columns: int = 100) -> np.ndarray:
    """Per pixel column i: the length of [i, i + 1] inside [x0 − w/2, x0 + w/2] (the area a
    vertical line covers in each pixel of a row), by interval overlap."""
    i = np.arange(columns, dtype=np.float64)
    return np.clip(np.minimum(i + 1, x0 + width / 2) - np.maximum(i, x0 - width / 2), 0, None)


def wire(scene, **wireframe) -> np.ndarray:
    samples = wireframe.pop("samples", 1)
    settings = RenderSettings(
        width=100,
        height=100,
        camera=ORTHO,
        shading="wireframe",
        samples=samples,
        wireframe={"line_color": WHITE, **wireframe},
    )
    return render(scene, settings).color[..., 3]


def quad(x0: float, x1: float, y0: float, y1: float, z: float, diagonal: str = "/") -> tuple:
    p = [[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]
    tris = [[0, 1, 2], [0, 2, 3]] if diagonal == "/" else [[0, 1, 3], [1, 2, 3]]
    return np.array(p, np.float32), np.array(tris)


@pytest.mark.parametrize("samples", [1, 4, 9])
@pytest.mark.parametrize("width", [1.0, 1.5, 3.0, 0.5])
def test_a_line_covers_the_area_of_its_width_in_output_pixels(samples, width):
    """The quad's left edge at screen x = 10.3 (not on a pixel boundary): in a row away from
    the corners and the diagonal, each pixel's alpha is the area the line covers in it, and
    the row's sum is the width, whatever the supersampling."""
    positions, tris = quad(world_x(10.3), 1.0, -1.0, 1.0, -2.0)
    alpha = wire(
        mesh_scene(positions, tris, material=Material(unlit=True)),
        line_width=width,
        samples=samples,
    )
    row = alpha[50, :30].astype(np.float64)
    np.testing.assert_allclose(row, area_covered(10.3, width)[:30], atol=4e-3)
    assert abs(row.sum() - width) < 5e-3


def test_diagonals_are_unbroken_and_as_thick():
    """The quad's 45° diagonal: every row it crosses has ink, summing to w / cos 45° (the
    line's horizontal thickness), where the old one-pixel DDA left a dotted line at samples 4."""
    positions, tris = quad(-1.0, 1.0, -1.0, 1.0, -2.0)
    for samples in (1, 4):
        alpha = wire(mesh_scene(positions, tris, material=Material(unlit=True)), samples=samples)
        sums = [alpha[y, 15:85].sum() for y in range(20, 80)]  # away from the borders
        np.testing.assert_allclose(sums, np.sqrt(2.0), rtol=0.06)
        assert min(alpha[y, 15:85].max() for y in range(20, 80)) > 0.5


def test_line_colour_and_the_triangles_colour():
    positions, tris = quad(world_x(10.5), 1.0, -1.0, 1.0, -2.0)
    scene = mesh_scene(
        positions, tris, material=Material(unlit=True, base_color=(0.2, 0.4, 0.6, 1))
    )
    red = render(
        scene,
        RenderSettings(
            width=100,
            height=100,
            camera=ORTHO,
            shading="wireframe",
            wireframe={"line_color": [1, 0, 0, 1]},
        ),
    )
    np.testing.assert_allclose(red.color[50, 10], [1, 0, 0, 1], atol=1e-6)  # centred: full
    own = render(scene, RenderSettings(width=100, height=100, camera=ORTHO, shading="wireframe"))
    np.testing.assert_allclose(own.color[50, 10], [0.2, 0.4, 0.6, 1], atol=1e-6)
    background = [0.1, 0.1, 0.1, 1.0]
    half = render(
        scene,
        RenderSettings(
            width=100,
            height=100,
            camera=ORTHO,
            shading="wireframe",
            background=background,
            wireframe={"line_color": [1, 1, 1, 1], "line_width": 0.5},
        ),
    )
    # half a pixel covered: half line, half background (premultiplied "over")
    np.testing.assert_allclose(half.color[50, 10], [0.55, 0.55, 0.55, 1], atol=1e-5)


def test_hidden_lines_are_removed_or_shown():
    """A small quad in front of a big one: the big one's diagonal runs under the small quad;
    removed by default, drawn with hidden_line_removal false. At pixel (66, 66) (world
    (0.4125, −0.4125): on the back diagonal x = −y, inside the front quad, 5 px from its
    own diagonal)."""
    back_p, back_t = quad(-1, 1, -1, 1, -3.0, diagonal="\\")
    front_p, front_t = quad(0.3, 0.7, -0.7, -0.3, -2.0)
    scene = mesh_scene(
        np.vstack([back_p, front_p]),
        np.vstack([back_t, front_t + 4]),
        material=Material(unlit=True),
    )
    removed = wire(scene)
    shown = wire(scene, hidden_line_removal=False)
    # a 45° line of width 1 through a pixel centre covers all of it but two corner
    # triangles with legs 1 − 1/√2
    through = 1 - (1 - 1 / np.sqrt(2)) ** 2
    assert removed[66, 66] == 0 and shown[66, 66] == pytest.approx(through, abs=2e-3)
    # the back diagonal outside the front quad is visible either way
    assert removed[30, 30] == pytest.approx(through, abs=2e-3) == shown[30, 30]


def test_a_batch_of_edges_with_no_visible_pixel_draws_nothing_and_does_not_fail(tmp_path):
    """Regression: the benchmarks' 100k-triangle sphere in a 128 × 96 frame has a batch of
    edges none of whose pixels is kept; the wireframe pass must skip that batch (it raised
    IndexError)."""
    import sys
    from pathlib import Path

    from renderer.loading import load_scene_file
    from renderer.render import render
    from renderer.settings import RenderSettings

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bench.scenes import sphere_scene

    sphere_scene(tmp_path / "sphere.glb", 250, 201)
    scene = load_scene_file(tmp_path / "sphere.glb")
    result = render(scene, RenderSettings(width=128, height=96, shading="wireframe"))
    drawn = result.color[..., 3] > 0
    assert drawn.sum() > 1000  # the sphere's visible edges are drawn
    assert not drawn[0].any() and not drawn[:, 0].any()  # and nothing around it
