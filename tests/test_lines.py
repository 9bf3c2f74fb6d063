"""glTF LINES, LINE_STRIP, LINE_LOOP and POINTS drawn as screen-aligned quads: the pixels they
cover, their depth and labels, against the geometry worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.render import render
from renderer.scene.gltf import load_gltf
from renderer.settings import RenderSettings
from tests.test_gltf_builder import GltfBuilder

# 40 × 40 pixels over x, y in [-20, 20] (ymag 20): world x → column x + 20, y → row 20 − y,
# pixel centres at half-integers; the camera at z = 10 looks down −z.
N = 40
ORTHO = {"eye": [0, 0, 10], "target": [0, 0, 0], "projection": "orthographic", "ymag": 20.0}


def _scene(positions, mode: int, indices=None, colour=(1.0, 0.5, 0.25, 1.0)):
    b = GltfBuilder()
    material = b.add("materials", {"pbrMetallicRoughness": {"baseColorFactor": list(colour)}})
    b.mesh(np.asarray(positions, np.float32), indices, mode=mode, material=material)
    b.scene(b.node(mesh=0))
    return load_gltf(b.glb())


def _render(scene, camera=ORTHO, **settings):
    return render(scene, RenderSettings(width=N, height=N, camera=camera, **settings))


def test_a_horizontal_line_of_width_3_covers_the_pixels_worked_out_by_hand():
    # y = 0.5 is row 19's centre: width 3 covers rows whose centres lie within 1.5 of it,
    # 18, 19, 20; x from −10 to 10 covers the columns whose centres lie in (10, 30): 10 … 29.
    result = _render(_scene([[-10, 0.5, 0], [10, 0.5, 0]], mode=1), line_width=3)
    covered = result.triangle_ids >= 0
    expected = np.zeros((N, N), bool)
    expected[18:21, 10:30] = True
    assert np.array_equal(covered, expected)
    # unlit: the base colour itself, whatever the lights (the headlight here)
    np.testing.assert_allclose(result.color[19, 15], [1.0, 0.5, 0.25, 1.0], atol=1e-6)
    assert (result.labels[covered] == 1).all() and (result.labels[~covered] == 0).all()
    np.testing.assert_allclose(result.depth[covered], 10.0, atol=1e-5)


def test_line_width_is_in_output_pixels_at_any_supersampling():
    one = _render(_scene([[-10, 0.5, 0], [10, 0.5, 0]], mode=1), line_width=3)
    four = _render(_scene([[-10, 0.5, 0], [10, 0.5, 0]], mode=1), line_width=3, samples=4)
    assert np.array_equal(one.triangle_ids >= 0, four.color[..., 3] > 0.99)


def test_a_point_of_size_5_covers_a_5_by_5_square():
    # (0.5, 0.5) is the centre of pixel (row 19, column 20): ±2.5 pixels → rows 17 … 21,
    # columns 18 … 22.
    result = _render(_scene([[0.5, 0.5, 0], [-9.5, -9.5, 0]], mode=0), point_size=5)
    covered = result.triangle_ids >= 0
    expected = np.zeros((N, N), bool)
    expected[17:22, 18:23] = True
    expected[27:32, 8:13] = True  # the second point: (−9.5, −9.5) is pixel (29, 10)
    assert np.array_equal(covered, expected)


@pytest.mark.parametrize(("mode", "closed"), [(2, True), (3, False)])
def test_a_line_loop_closes_and_a_strip_does_not(mode, closed):
    # a square's outline through pixel centres: x, y ∈ {−9.5, 10.5}
    square = [[-9.5, -9.5, 0], [10.5, -9.5, 0], [10.5, 10.5, 0], [-9.5, 10.5, 0]]
    covered = _render(_scene(square, mode=mode), line_width=1).triangle_ids >= 0
    column, top, bottom = 10, 9, 29  # x = −9.5: column 10; y = 10.5: row 9, y = −9.5: row 29
    middle = slice(top + 1, bottom)
    assert covered[bottom, 11:30].all() and covered[middle, 30].all()  # first two segments
    assert covered[top, 11:30].all()  # the third
    assert covered[middle, column].all() == closed  # the fourth closes the loop
    assert not covered[middle, column].any() or closed


def test_indexed_lines_and_the_loops_segments():
    from renderer.scene.gltf.geometry import line_segments

    order = np.array([3, 1, 4, 1, 5])
    assert line_segments(order, 1).tolist() == [[3, 1], [4, 1]]  # the odd last one dropped
    assert line_segments(order, 3).tolist() == [[3, 1], [1, 4], [4, 1], [1, 5]]
    assert line_segments(order, 2).tolist() == [[3, 1], [1, 4], [4, 1], [1, 5], [5, 3]]
    scene = _scene([[-10, 0.5, 0], [0, 0, 0], [10, 0.5, 0]], mode=1, indices=np.uint16([0, 2]))
    assert (_render(scene, line_width=3).triangle_ids >= 0).sum() == 60


def test_depth_along_a_receding_line_is_the_segments_own():
    # Perspective, 90° fov, square image: the pixel column c at the middle rows looks along
    # x = k·d with k = (c + 0.5) / 20 − 1. The segment from (−1, 0, −2) to (1, 0, −6) has
    # x = −1 + 2t at d = 2 + 4t; the ray meets it where k (2 + 4t) = −1 + 2t.
    camera = {"eye": [0, 0, 0], "target": [0, 0, -1], "yfov_deg": 90.0}
    result = _render(_scene([[-1, 0, -2], [1, 0, -6]], mode=1), camera=camera, line_width=2)
    rows = result.depth[19:21]  # y = 0 is the boundary between rows 19 and 20
    covered = np.isfinite(rows)
    assert covered.all(axis=0).sum() >= 10  # the line spans columns 10 … 25
    assert (covered[0] == covered[1]).all() and not np.isfinite(result.depth[17]).any()
    k = (np.arange(N) + 0.5) / 20 - 1
    t = (1 + 2 * k) / (2 - 4 * k)
    expected = np.broadcast_to(2 + 4 * t, (2, N))
    np.testing.assert_allclose(rows[covered], expected[covered], rtol=1e-5)


def test_lines_cast_no_shadow_and_are_drawn_beside_triangles():
    b = GltfBuilder()
    b.mesh(
        np.float32([[-20, -20, -5], [20, -20, -5], [20, 20, -5], [-20, 20, -5]]),
        np.uint16([0, 1, 2, 0, 2, 3]),
    )
    b.mesh(np.float32([[-10, 0.5, 0], [10, 0.5, 0]]), mode=1)
    b.scene(b.node(mesh=0), b.node(mesh=1))
    scene = load_gltf(b.glb())
    lit = _render(scene, line_width=3)
    shadowed = _render(scene, line_width=3, shadows=True)
    floor = lit.labels == 1
    np.testing.assert_allclose(shadowed.color[floor], lit.color[floor], atol=1e-6)
    assert (lit.labels[18:21, 10:30] == 2).all()  # the line's node, in front of the floor
    assert floor.sum() == N * N - 60


def test_native_meshes_draw_lines_and_points_too():
    from renderer.scene.native import load_native

    doc = {
        "meshes": [
            {
                "type": "mesh",
                "positions": [[-10, 0.5, 0], [10, 0.5, 0], [0.5, -9.5, 0]],
                "lines": [[0, 1]],
                "points": [2],
                "material": 0,
            }
        ],
        "materials": [{"color": [0.2, 0.4, 0.6]}],
    }
    result = _render(load_native(doc), line_width=3, point_size=5)
    expected = np.zeros((N, N), bool)
    expected[18:21, 10:30] = True
    expected[27:32, 18:23] = True  # (0.5, −9.5) is pixel (29, 20)
    assert np.array_equal(result.triangle_ids >= 0, expected)
    np.testing.assert_allclose(result.color[29, 20, :3], [0.2, 0.4, 0.6], atol=1e-6)


def test_a_native_line_index_out_of_range_names_it():
    from renderer.errors import SceneError
    from renderer.scene.native import load_native

    doc = {"meshes": [{"type": "mesh", "positions": [[0, 0, 0], [1, 0, 0]], "lines": [[0, 2]]}]}
    with pytest.raises(SceneError) as err:
        load_native(doc)
    assert err.value.errors[0]["loc"] == ["scene", "meshes", 0, "lines", 0]
