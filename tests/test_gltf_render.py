"""glTF scenes through the lead's pipeline: where pixels land and what colour they get.

A 2×2 quad at z = 0 seen from distance 5 with tan(yfov/2) = 0.4 spans exactly half the image
(NDC ±0.5): pixel columns and rows 16..47 of a 64×64 frame, its edges on pixel boundaries.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.render import render
from renderer.scene.gltf import load_gltf
from renderer.settings import CameraSettings, RenderSettings
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, QUAD_UVS, GltfBuilder

YFOV = 2 * math.atan(0.4)
SIZE = 64


def unlit_quad(
    colour=(1.0, 0.0, 0.0, 1.0), *, material: dict | None = None, **attributes
) -> GltfBuilder:
    b = GltfBuilder()
    mat = {
        "pbrMetallicRoughness": {"baseColorFactor": list(colour)},
        "extensions": {"KHR_materials_unlit": {}},
    }
    mat.update(material or {})
    b.add("materials", mat)
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0, **attributes)
    return b


def covered(alpha: np.ndarray) -> tuple[slice, slice]:
    rows = np.flatnonzero(alpha.max(axis=1) > 0)
    cols = np.flatnonzero(alpha.max(axis=0) > 0)
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def settings(**kw) -> RenderSettings:
    return RenderSettings(width=SIZE, height=SIZE, **kw)


def test_red_unlit_quad_with_a_camera_setting() -> None:
    b = unlit_quad()
    b.scene(b.node(mesh=0))
    cam = CameraSettings(eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(YFOV))
    result = render(load_gltf(b.glb()), settings(camera=cam))
    assert covered(result.color[..., 3]) == (slice(16, 48), slice(16, 48))
    np.testing.assert_allclose(result.color[16:48, 16:48], np.tile([1, 0, 0, 1], (32, 32, 1)))
    assert result.color[:16].max() == 0 and result.color[48:].max() == 0
    np.testing.assert_allclose(result.depth[16:48, 16:48], 5.0, rtol=1e-6)
    assert np.isinf(result.depth[0, 0])
    assert (result.labels[16:48, 16:48] == 1).all()  # node 0 → label 1


def test_gltf_camera_node_is_used_without_a_camera_setting() -> None:
    b = unlit_quad((0, 0, 1, 1))
    b.add(
        "cameras",
        {"type": "perspective", "perspective": {"yfov": YFOV, "znear": 0.1, "aspectRatio": 1}},
    )
    # camera 1 unit to the right: the quad moves left by 0.5 NDC = 16 pixels
    camera_parent = b.node(translation=[1, 0, 0], children=[1])
    b.node(camera=0, translation=[0, 0, 5])
    b.scene(b.node(mesh=0), camera_parent)
    result = render(load_gltf(b.glb()), settings())
    assert covered(result.color[..., 3]) == (slice(16, 48), slice(0, 32))
    np.testing.assert_allclose(result.color[20, 10], [0, 0, 1, 1])
    np.testing.assert_allclose(result.depth[16:48, 0:32], 5.0, rtol=1e-6)


def test_orthographic_gltf_camera() -> None:
    b = unlit_quad()
    b.add(
        "cameras",
        {"type": "orthographic", "orthographic": {"xmag": 4, "ymag": 4, "znear": 0.1, "zfar": 20}},
    )
    b.scene(b.node(mesh=0), b.node(camera=0, translation=[0, 0, 3]))
    result = render(load_gltf(b.glb()), settings())
    # half height 4: the quad's ±1 covers the middle quarter, rows and columns 24..39
    assert covered(result.color[..., 3]) == (slice(24, 40), slice(24, 40))
    np.testing.assert_allclose(result.depth[24:40, 24:40], 3.0, rtol=1e-6)


def test_camera_rotated_by_its_node() -> None:
    # camera at +X looking back at the origin: rotation of +90° about y turns -Z into -X
    b = unlit_quad(material={"doubleSided": True})
    b.add("cameras", {"type": "perspective", "perspective": {"yfov": YFOV, "znear": 0.1}})
    s = math.sqrt(0.5)
    # the quad turned to face +X (rotation -90°... +90° about y maps its +Z normal to +X)
    b.scene(
        b.node(mesh=0, rotation=[0, s, 0, s]),
        b.node(camera=0, translation=[5, 0, 0], rotation=[0, s, 0, s]),
    )
    result = render(load_gltf(b.glb()), settings())
    assert covered(result.color[..., 3]) == (slice(16, 48), slice(16, 48))


def test_vertex_colours_multiply_the_base_colour() -> None:
    colours = np.tile(np.array([0, 255, 0, 255], np.uint8), (4, 1))
    b = unlit_quad((0.5, 1, 1, 1), COLOR_0=colours)
    colour_accessor = b.doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"]
    b.doc["accessors"][colour_accessor]["normalized"] = True
    b.scene(b.node(mesh=0))
    cam = CameraSettings(eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(YFOV))
    result = render(load_gltf(b.glb()), settings(camera=cam))
    np.testing.assert_allclose(result.color[32, 32], [0, 1, 0, 1], atol=1e-6)


def test_mask_below_cutoff_draws_nothing_and_above_draws() -> None:
    cam = CameraSettings(eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(YFOV))
    for alpha, drawn in [(0.3, False), (0.7, True)]:
        b = unlit_quad((1, 1, 1, alpha), material={"alphaMode": "MASK", "alphaCutoff": 0.5})
        b.scene(b.node(mesh=0))
        result = render(load_gltf(b.glb()), settings(camera=cam))
        assert (result.color[32, 32, 3] > 0) == drawn


@pytest.mark.parametrize("scale", [[1, 1, 1], [-1, 1, 1], [1, -1, -1]])
def test_negative_scale_keeps_front_faces_with_culling(scale) -> None:
    # single-sided quad facing +Z; a mirroring node must not turn it into a back face
    b = unlit_quad()
    b.scene(b.node(mesh=0, scale=scale))
    cam = CameraSettings(eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(YFOV))
    scene = load_gltf(b.glb())
    result = render(scene, settings(camera=cam, cull_backfaces=True))
    if scale[2] < 0:  # mirrored in z: its front now faces −Z, away from the camera
        assert result.color[..., 3].max() == 0
    else:
        assert covered(result.color[..., 3]) == (slice(16, 48), slice(16, 48))


def test_drake_like_scene_z_up_no_normals() -> None:
    # Drake sends z-up geometry under a y-up root, no normals, uint32 indices, a camera node
    b = GltfBuilder()
    b.add("materials", {"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1]}})
    floor = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    b.mesh(floor, QUAD_INDICES.astype(np.uint32), material=0, TEXCOORD_0=QUAD_UVS)
    s = math.sqrt(0.5)
    b.add(
        "cameras",
        {
            "type": "perspective",
            "perspective": {"yfov": YFOV, "znear": 0.01, "zfar": 10, "aspectRatio": 1},
        },
    )
    geometry = b.node(mesh=0)
    world = b.node(rotation=[-s, 0, 0, s], children=[geometry])  # z-up → y-up
    camera = b.node(name="Camera Node", camera=0, translation=[0, 5, 0], rotation=[-s, 0, 0, s])
    b.scene(world, camera)
    scene = load_gltf(b.glb())
    prim = scene.meshes[0].primitives[0]
    np.testing.assert_allclose(prim.normals, np.tile([0, 0, 1], (4, 1)))
    result = render(scene, settings())
    # the floor (z = 0 plane in Drake's frame) is seen from 5 m above: the middle half
    assert covered(result.color[..., 3]) == (slice(16, 48), slice(16, 48))
    # lit head-on by the headlight: the world normal points at the camera (+y)
    np.testing.assert_allclose(result.normals[32, 32], [0, 1, 0], atol=1e-6)


def two_camera_scene() -> GltfBuilder:
    b = unlit_quad()
    persp = {"type": "perspective", "perspective": {"yfov": YFOV, "znear": 0.1, "aspectRatio": 1}}
    b.add("cameras", persp)
    b.add("cameras", persp)
    # camera 0 straight on; camera 1 shifted right by 1 (the quad lands 16 px further left)
    b.scene(
        b.node(mesh=0),
        b.node(camera=0, translation=[0, 0, 5]),
        b.node(camera=1, translation=[1, 0, 5]),
    )
    return b


def test_gltf_camera_setting_picks_the_camera() -> None:
    scene = load_gltf(two_camera_scene().glb())
    first = render(scene, settings())
    assert covered(first.color[..., 3]) == (slice(16, 48), slice(16, 48))
    second = render(scene, settings(camera=CameraSettings(gltf_camera=1)))
    assert covered(second.color[..., 3]) == (slice(16, 48), slice(0, 32))


def test_wider_output_keeps_the_vertical_field_of_view() -> None:
    # aspectRatio 1 but a 128 × 64 output: no stretching; yfov holds vertically, the view widens
    scene = load_gltf(two_camera_scene().glb())
    result = render(scene, RenderSettings(width=128, height=64))
    assert covered(result.color[..., 3]) == (slice(16, 48), slice(48, 80))


def test_settings_scene_selects_a_gltf_scene() -> None:
    b = unlit_quad()
    b.add("meshes", {"primitives": [dict(b.doc["meshes"][0]["primitives"][0])]})
    b.scene(b.node(mesh=0, translation=[-0.5, 0, 0]))
    b.scene(b.node(mesh=1, translation=[0.5, 0, 0]))
    scene = load_gltf(b.glb())
    cam = CameraSettings(eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(YFOV))
    # 0.5 units at distance 5 with tan(yfov/2) = 0.4 is 0.25 NDC = 8 pixels
    assert covered(render(scene, settings(camera=cam)).color[..., 3])[1] == slice(8, 40)
    assert covered(render(scene, settings(camera=cam, scene=1)).color[..., 3])[1] == slice(24, 56)
    assert render(scene, settings(camera=cam, scene=1)).labels[32, 50] == 2  # node 1


def TEXTURES_SAMPLED(f):  # noqa: N802 - kept from when texture sampling was pending
    return f


@TEXTURES_SAMPLED
def test_base_colour_texture_orientation() -> None:
    # a 2 × 2 texture: image row 0 = red, green; row 1 = blue, white. glTF uv (0, 0) is the
    # image's top-left, and QUAD_UVS put it at the quad's top-left corner (−1, +1)
    from tests.test_gltf_builder import png_bytes

    texels = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    b = GltfBuilder()
    tex = b.texture(png_bytes(texels), {"magFilter": 9728, "minFilter": 9728})
    b.add(
        "materials",
        {
            "pbrMetallicRoughness": {"baseColorTexture": {"index": tex}},
            "extensions": {"KHR_materials_unlit": {}},
        },
    )
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0, TEXCOORD_0=QUAD_UVS)
    b.scene(b.node(mesh=0))
    cam = CameraSettings(eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(YFOV))
    result = render(load_gltf(b.glb()), settings(camera=cam, texture_filter="nearest"))
    # quadrant centres of the quad (rows/columns 16..47): top-left red, top-right green,
    # bottom-left blue, bottom-right white (sRGB 0/255 are linear 0/1 exactly)
    np.testing.assert_allclose(result.color[24, 24], [1, 0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(result.color[24, 40], [0, 1, 0, 1], atol=1e-6)
    np.testing.assert_allclose(result.color[40, 24], [0, 0, 1, 1], atol=1e-6)
    np.testing.assert_allclose(result.color[40, 40], [1, 1, 1, 1], atol=1e-6)
