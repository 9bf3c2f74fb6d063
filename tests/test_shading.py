"""Shading modes and the Phong reflectance model, against the formula evaluated by hand."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.render import render
from renderer.scene.model import Light, Material, Mesh, Node, Scene
from renderer.scene.native import load_native
from renderer.scene.primitives import uv_sphere
from renderer.settings import RenderSettings
from tests.helpers import camera_at_origin, mesh_scene, png_base64, unit_sphere_hits


def _sphere_scene(
    lights: list[tuple[Light, np.ndarray]],
    material: Material,
    segments: int,
    rings: int,
    centre: np.ndarray,
) -> Scene:
    prim = uv_sphere(1.0, segments, rings)
    prim.material = 0
    nodes = [
        Node(
            mesh=0,
            matrix=np.array(
                [[1, 0, 0, centre[0]], [0, 1, 0, centre[1]], [0, 0, 1, centre[2]], [0, 0, 0, 1.0]]
            ),
        )
    ]
    scene = Scene(meshes=[Mesh(primitives=[prim])], materials=[material], nodes=nodes)
    for i, (light, pose) in enumerate(lights):
        scene.lights.append(light)
        scene.nodes.append(Node(matrix=pose, light=i))
    scene.roots = list(range(len(scene.nodes)))
    return scene


def _pose(position, direction) -> np.ndarray:
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(d, up)
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(right, d), -d, position
    return m


def _phong_by_hand(p, n, v, kd, ks, shininess, ambient, lights):
    """The README's formula, evaluated independently of renderer.shading.lighting: (N, 3)."""
    out = np.tile(kd * ambient, (p.shape[0], 1))
    for kind, colour, pos_or_dir in lights:
        if kind == "directional":
            L = np.tile(-pos_or_dir / np.linalg.norm(pos_or_dir), (p.shape[0], 1))
            falloff = np.ones(p.shape[0])
        else:
            d = pos_or_dir - p
            dist = np.linalg.norm(d, axis=1)
            L = d / dist[:, None]
            falloff = 1.0 / dist**2
        ndl = np.sum(n * L, axis=1)
        R = 2 * ndl[:, None] * n - L
        vdr = np.sum(v * R, axis=1)
        spec = np.where(ndl > 0, np.maximum(vdr, 0) ** shininess, 0)
        out += (kd * np.maximum(ndl, 0)[:, None] + ks * spec[:, None]) * (colour * falloff[:, None])
    return out


def test_phong_sphere_matches_the_formula_on_the_true_sphere():
    centre = np.array([0.0, 0.0, -4.0])
    kd, ks, shininess = np.array([0.7, 0.5, 0.3]), np.array([0.4, 0.4, 0.4]), 20.0
    material = Material(
        phong={"kd": kd, "ks": ks, "shininess": shininess, "ka": kd, "ke": np.zeros(3)}
    )
    sun_dir = np.array([-0.4, -0.5, -1.0])
    lamp = np.array([2.0, 2.0, 0.0])
    lights = [
        (Light(type="directional", color=np.array([0.8, 0.8, 0.8])), _pose([0, 0, 0], sun_dir)),
        (
            Light(type="point", color=np.array([1.0, 0.9, 0.8]), intensity=6.0),
            _pose(lamp, [0, 0, -1]),
        ),
    ]
    scene = _sphere_scene(lights, material, 512, 256, centre)
    w = h = 160
    fov = 40.0
    result = render(
        scene,
        RenderSettings(width=w, height=h, camera=camera_at_origin(fov), ambient=[0.1, 0.1, 0.1]),
    )
    # Ray–sphere intersection at every pixel centre.
    d, t, disc = unit_sphere_hits(w, h, fov, centre)
    hit = disc > 0
    p = d * t[:, None]
    n = p - centre
    expected = _phong_by_hand(
        p,
        n,
        -d,
        kd,
        ks,
        shininess,
        0.1,
        [("directional", np.array([0.8] * 3), sun_dir), ("point", np.array([6.0, 5.4, 4.8]), lamp)],
    )
    got = result.color.reshape(-1, 4)[:, :3]
    covered = result.color.reshape(-1, 4)[:, 3] == 1
    # Compare where both the true sphere and the mesh cover the pixel, away from the rim.
    inner = hit & covered & (disc > 0.02)
    mse = np.mean((np.clip(got[inner], 0, 1) - np.clip(expected[inner], 0, 1)) ** 2)
    psnr = 10 * np.log10(1.0 / mse)
    assert inner.sum() > 5000
    assert psnr >= 40.0


def test_flat_shading_is_uniform_inside_each_triangle():
    doc = {
        "meshes": [{"type": "sphere", "kind": "ico", "subdivisions": 2}],
        "lights": [{"type": "point", "position": [2, 2, 3], "intensity": 10}],
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
    }
    result = render(load_native(doc), RenderSettings(width=200, height=200, shading="flat"))
    ids = result.triangle_ids.ravel()
    colour = result.color.reshape(-1, 4)[:, :3]
    covered = ids >= 0
    assert np.unique(ids[covered]).size > 100
    order = np.argsort(ids[covered], kind="stable")
    sorted_ids, sorted_col = ids[covered][order], colour[covered][order]
    starts = np.flatnonzero(np.r_[True, sorted_ids[1:] != sorted_ids[:-1]])
    first = np.repeat(sorted_col[starts], np.diff(np.r_[starts, sorted_ids.size]), axis=0)
    assert np.array_equal(sorted_col, first)


def test_gouraud_loses_a_highlight_inside_a_large_triangle_and_phong_keeps_it():
    # A big quad facing the camera; a point light right in front of one triangle's interior.
    quad = np.array([[-4, -4, -5], [4, -4, -5], [4, 4, -5], [-4, 4, -5]], np.float32)
    normals = np.tile(np.float32([0, 0, 1]), (4, 1))
    material = Material(
        phong={"kd": np.array([0.2, 0.2, 0.2]), "ks": np.array([1.0, 1, 1]), "shininess": 200.0}
    )
    scene = mesh_scene(quad, [[0, 1, 2], [0, 2, 3]], normals=normals, material=material)
    scene.lights.append(Light(type="point", intensity=4.0))
    scene.nodes.append(Node(matrix=_pose([1.0, -1.0, -3.0], [0, 0, -1]), light=0))
    scene.roots.append(1)
    settings = dict(width=128, height=128, camera=camera_at_origin(90))
    phong = render(scene, RenderSettings(shading="phong", **settings)).color[..., 0]
    gouraud = render(scene, RenderSettings(shading="gouraud", **settings)).color[..., 0]
    # The highlight (reflection of the light seen from the eye) is near the projection of the
    # point halfway between eye and light direction, inside triangle 0.
    assert phong.max() > 0.8
    assert gouraud.max() < 0.2 * phong.max()


def test_headlight_rule():
    quad = np.array([[-9, -9, -2], [9, -9, -2], [9, 9, -2], [-9, 9, -2]], np.float32)
    material = Material(phong={"kd": np.array([0.5, 0.25, 0.125]), "ks": np.zeros(3)})
    scene = mesh_scene(quad, [[0, 1, 2], [0, 2, 3]], material=material)
    cam = camera_at_origin(60)
    lit = render(scene, RenderSettings(width=8, height=8, camera=cam, ambient=[0.2] * 3))
    dark = render(
        scene, RenderSettings(width=8, height=8, camera=cam, ambient=[0.2] * 3, headlight=False)
    )
    # Headlight along the view axis: N·L = 1 on the facing plane, so I = K_D (1 + I_AL).
    assert np.allclose(lit.color[..., :3], [0.6, 0.3, 0.15], atol=1e-6)
    assert np.allclose(dark.color[..., :3], [0.1, 0.05, 0.025], atol=1e-6)


def test_point_and_spot_lights_follow_inverse_square_and_the_cone():
    quad = np.array([[-20, -20, -4], [20, -20, -4], [20, 20, -4], [-20, 20, -4]], np.float32)
    material = Material(phong={"kd": np.ones(3), "ks": np.zeros(3), "ka": np.zeros(3)})
    scene = mesh_scene(quad, [[0, 1, 2], [0, 2, 3]], material=material)
    scene.lights = [
        Light(type="spot", intensity=8.0, inner_cone=np.radians(10), outer_cone=np.radians(20))
    ]
    scene.nodes.append(Node(matrix=_pose([0, 0, -2.0], [0, 0, -1]), light=0))
    scene.roots.append(1)
    w = 101
    result = render(scene, RenderSettings(width=w, height=w, camera=camera_at_origin(90)))
    row = result.color[50, :, 0]
    x = ((np.arange(w) + 0.5) / w * 2 - 1) * 4.0  # world x on the plane at depth 4
    d2 = x**2 + 4.0
    cos_l = 2.0 / np.sqrt(d2)  # N·L and the cone angle cosine coincide (light on the axis)
    scale = 1 / (np.cos(np.radians(10)) - np.cos(np.radians(20)))
    cone = np.clip((cos_l - np.cos(np.radians(20))) * scale, 0, 1) ** 2
    expected = 8.0 / d2 * cos_l * cone
    assert np.allclose(row, expected, rtol=1e-4, atol=1e-6)


def test_normals_and_unlit_modes():
    quad = np.array([[-9, -9, -2], [9, -9, -2], [9, 9, -2], [-9, 9, -2]], np.float32)
    material = Material(base_color=np.array([0.3, 0.6, 0.9, 1.0], np.float32), metallic=0.0)
    scene = mesh_scene(quad, [[0, 1, 2], [0, 2, 3]], material=material)
    cam = camera_at_origin(60)
    n = render(scene, RenderSettings(width=4, height=4, camera=cam, shading="normals"))
    assert np.allclose(n.color[..., :3], [0.5, 0.5, 1.0], atol=1e-6)
    assert np.allclose(n.normals, [0, 0, 1], atol=1e-6)
    u = render(scene, RenderSettings(width=4, height=4, camera=cam, shading="unlit"))
    assert np.allclose(u.color[..., :3], [0.3, 0.6, 0.9], atol=1e-6)


def test_wireframe_draws_the_edges_anti_aliased():
    """The quad's edges lie on pixel boundaries 10 and 90: a 1-pixel line on a boundary
    covers half of each pixel beside it (tests/test_wireframe.py checks coverage in detail);
    inside, only the diagonal."""
    quad = np.array([[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]], np.float32)
    scene = mesh_scene(quad, [[0, 1, 2], [0, 2, 3]], material=Material(unlit=True))
    cam = camera_at_origin(projection="orthographic", ymag=1.25)
    result = render(scene, RenderSettings(width=100, height=100, camera=cam, shading="wireframe"))
    alpha = result.color[..., 3]
    for y, x in ((50, 9), (50, 10), (50, 89), (50, 90), (9, 50), (10, 50), (89, 50), (90, 50)):
        assert alpha[y, x] == pytest.approx(0.5, abs=1e-3), (y, x)
    assert alpha[50, 8] == 0 and alpha[50, 11] == 0 and alpha[5, 5] == 0 and alpha[30, 60] == 0
    inside = alpha[12:88, 12:88] > 0
    assert np.all((inside.sum(axis=1) >= 1) & (inside.sum(axis=1) <= 3))  # the diagonal


def test_vertex_colours_modulate_the_base_colour():
    quad = np.array([[-9, -9, -2], [9, -9, -2], [9, 9, -2], [-9, 9, -2]], np.float32)
    colors = np.tile(np.float32([0.5, 1.0, 0.25, 1.0]), (4, 1))
    scene = mesh_scene(quad, [[0, 1, 2], [0, 2, 3]], colors=colors, material=Material(unlit=True))
    result = render(
        scene, RenderSettings(width=4, height=4, camera=camera_at_origin(60), shading="unlit")
    )
    assert np.allclose(result.color[..., :3], [0.5, 1.0, 0.25], atol=1e-6)


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat", "unlit", "normals", "wireframe"])
def test_every_shading_mode_is_deterministic(shading):
    doc = {
        "meshes": [{"type": "torus"}, {"type": "cube", "translation": [0, 0, -1]}],
        "lights": [{"type": "point", "position": [1, 2, 3], "intensity": 5}],
        "camera": {"eye": [0, 2, 3], "target": [0, 0, 0]},
    }
    settings = RenderSettings(width=64, height=48, shading=shading, samples=4)
    a = render(load_native(doc), settings)
    b = render(load_native(doc), settings)
    assert np.array_equal(a.color, b.color) and np.array_equal(a.depth, b.depth)
    assert (a.color[..., 3] > 0).sum() > 200


@pytest.mark.parametrize(
    "name", ["cube", "uv_sphere", "icosphere", "plane", "cylinder", "cone", "torus"]
)
def test_generated_primitives_wind_counter_clockwise_along_their_normals(name):
    from renderer.scene import primitives

    prim = getattr(primitives, name)()
    p, f = prim.positions.astype(np.float64), prim.indices
    face_n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    area = np.linalg.norm(face_n, axis=1)
    ok = area > 1e-9  # the UV sphere's pole triangles are degenerate
    agree = np.einsum("ij,ij->i", face_n[ok], prim.normals[f[ok]].mean(axis=1))
    assert ok.sum() > 0 and np.all(agree > 0)
    assert np.allclose(np.linalg.norm(prim.normals, axis=1), 1.0, atol=1e-6)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = c / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def test_flat_shading_applies_the_base_colour_texture_with_per_face_lighting():
    # A 2 x 2 texture on a quad facing the camera; the headlight along the view gives N·L = 1
    # on the face, ks = 0, so every pixel is K_A I_AL + K_D = texel_linear × (0.1 + 1).
    texels = np.array([[[200, 30, 30], [30, 200, 30]], [[30, 30, 200], [128, 128, 128]]], np.uint8)
    doc = {
        "meshes": [
            {
                "type": "mesh",
                "positions": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
                "indices": [[0, 1, 2], [0, 2, 3]],
                "uvs": [[0, 1], [1, 1], [1, 0], [0, 0]],
                "material": 0,
            }
        ],
        "materials": [
            {
                "color": [1, 1, 1],
                "ks": [0, 0, 0],
                "textures": {"base_color": {"image": png_base64(texels)}},
            }
        ],
    }
    cam = {"eye": [0, 0, 3], "target": [0, 0, 0], "projection": "orthographic", "ymag": 1.0}
    settings = RenderSettings(
        width=40, height=40, camera=cam, shading="flat", texture_filter="nearest"
    )
    color = render(load_native(doc), settings).color
    expected = _srgb_to_linear(texels.astype(np.float64)) * 1.1
    # image rows run down, v runs down the texture: pixel quadrant (row, col) shows texel (row, col)
    for row in range(2):
        for col in range(2):
            block = color[row * 20 + 2 : row * 20 + 18, col * 20 + 2 : col * 20 + 18, :3]
            np.testing.assert_allclose(
                block.reshape(-1, 3), np.broadcast_to(expected[row, col], (256, 3)), atol=2e-3
            )
