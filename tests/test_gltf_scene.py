"""Nodes (matrix, TRS, hierarchy, instancing), scenes, cameras, lights, extensions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.errors import LimitError, SceneError
from renderer.scene.gltf import load_gltf
from renderer.settings import Limits
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, GltfBuilder


def quad_builder() -> GltfBuilder:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    return b


def test_trs_composes_translation_rotation_scale() -> None:
    b = quad_builder()
    half = math.sqrt(0.5)  # 90° about z: quaternion (0, 0, sin 45°, cos 45°)
    b.scene(b.node(mesh=0, translation=[1, 2, 3], rotation=[0, 0, half, half], scale=[2, 3, 4]))
    m = load_gltf(b.glb()).nodes[0].matrix
    assert m.dtype == np.float64
    # T·R·S applied to x̂: S → (2,0,0), R → (0,2,0), T → (1,4,3)
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 4, 3, 1], atol=1e-12)
    np.testing.assert_allclose(m @ [0, 1, 0, 1], [-2, 2, 3, 1], atol=1e-12)
    np.testing.assert_allclose(m @ [0, 0, 1, 1], [1, 2, 7, 1], atol=1e-12)


def test_matrix_is_column_major() -> None:
    b = quad_builder()
    b.scene(b.node(mesh=0, matrix=[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 5, 6, 7, 1]))
    m = load_gltf(b.glb()).nodes[0].matrix
    np.testing.assert_array_equal(m[:3, 3], [5, 6, 7])
    np.testing.assert_array_equal(m[3], [0, 0, 0, 1])


def test_unnormalized_quaternion_is_normalized() -> None:
    b = quad_builder()
    b.scene(b.node(mesh=0, rotation=[0, 0, 0, 0.5]))
    np.testing.assert_allclose(load_gltf(b.glb()).nodes[0].matrix, np.eye(4))


def test_hierarchy_and_instancing_world_matrices() -> None:
    b = quad_builder()
    left = b.node(mesh=0, translation=[-2, 0, 0])
    right = b.node(mesh=0, translation=[2, 0, 0], scale=[1, 1, -1])
    root = b.node(children=[left, right], translation=[0, 10, 0])
    b.scene(root)
    scene = load_gltf(b.glb())
    assert scene.roots == [2]
    items = scene.draw_items()
    assert [item.node for item in items] == [0, 1]
    assert items[0].primitive is items[1].primitive  # one mesh, two instances
    np.testing.assert_array_equal(items[0].world[:3, 3], [-2, 10, 0])
    np.testing.assert_array_equal(items[1].world[:3, 3], [2, 10, 0])
    # negative scale: the loader keeps the winding, the world determinant tells the pipeline
    assert np.linalg.det(items[1].world) == pytest.approx(-1)
    np.testing.assert_array_equal(items[1].primitive.indices, [[0, 1, 2], [0, 2, 3]])
    assert scene.triangle_count == 4


def test_default_scene_and_all_scenes() -> None:
    b = quad_builder()
    n0, n1 = b.node(mesh=0), b.node(mesh=0)
    b.scene(n0)
    b.scene(n1)
    b.doc["scene"] = 1
    scene = load_gltf(b.glb())
    assert scene.scenes == [[0], [1]]
    assert scene.roots == [1]
    assert scene.select_scene(0).roots == [0]


def test_without_scene_field_scene_zero_and_without_scenes_every_root() -> None:
    b = quad_builder()
    n0, n1 = b.node(mesh=0), b.node(mesh=0)
    child = b.node(mesh=0)
    b.doc["nodes"][n1]["children"] = [child]
    b.add("scenes", {"nodes": [n1]})
    assert load_gltf(b.glb()).roots == [n1]
    del b.doc["scenes"]
    scene = load_gltf(b.glb())
    assert scene.roots == [n0, n1]
    assert scene.scenes == []


@pytest.mark.parametrize(
    ("children", "loc"),
    [([5], "/nodes/1/children/0"), ([1], "/nodes/1/children/0"), ([2], "/nodes/1/children/0")],
)
def test_bad_hierarchies(children, loc) -> None:
    # out of range; a node its own child; a second parent for node 0
    b = quad_builder()
    b.node(mesh=0, children=[2])
    b.node(mesh=0, children=children)
    b.node(mesh=0)
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == loc


def test_hierarchy_cycle() -> None:
    b = quad_builder()
    b.node(children=[1])
    b.node(children=[0])
    with pytest.raises(SceneError, match="cycle"):
        load_gltf(b.glb())


def test_scene_listing_a_child_node() -> None:
    b = quad_builder()
    b.node(children=[1])
    b.node(mesh=0)
    b.scene(0, 1)
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/scenes/0/nodes/1"


def test_bad_default_scene_index() -> None:
    b = quad_builder()
    b.scene(b.node(mesh=0))
    b.doc["scene"] = 3
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/scene"


def test_cameras_map_with_their_nodes() -> None:
    b = quad_builder()
    b.add(
        "cameras",
        {"type": "perspective", "perspective": {"yfov": 0.7, "znear": 0.1, "aspectRatio": 1.5}},
    )
    b.add(
        "cameras",
        {
            "type": "orthographic",
            "orthographic": {"xmag": 2, "ymag": 1, "znear": 0, "zfar": 50},
        },
    )
    b.scene(b.node(mesh=0), b.node(camera=1, translation=[0, 0, 9]), b.node(camera=0))
    scene = load_gltf(b.glb())
    persp, ortho = scene.cameras
    assert (persp.projection, persp.yfov, persp.aspect, persp.znear, persp.zfar) == (
        "perspective",
        0.7,
        1.5,
        0.1,
        None,
    )
    assert (ortho.projection, ortho.xmag, ortho.ymag, ortho.znear, ortho.zfar) == (
        "orthographic",
        2.0,
        1.0,
        0.0,
        50.0,
    )
    assert scene.nodes[1].camera == 1 and scene.nodes[2].camera == 0
    (cam0, world0), (cam1, world1) = scene.world_cameras()
    assert cam0 is persp and cam1 is ortho
    np.testing.assert_array_equal(world1[:3, 3], [0, 0, 9])


@pytest.mark.parametrize(
    ("camera", "loc"),
    [
        (
            {"type": "perspective", "perspective": {"yfov": 0, "znear": 0.1}},
            "/cameras/0/perspective/yfov",
        ),
        (
            {"type": "perspective", "perspective": {"yfov": 1, "znear": 1, "zfar": 0.5}},
            "/cameras/0/perspective/zfar",
        ),
        ({"type": "perspective"}, "/cameras/0/perspective"),
        ({"type": "fisheye"}, "/cameras/0/type"),
        (
            {"type": "orthographic", "orthographic": {"xmag": 1, "ymag": 0, "znear": 0, "zfar": 1}},
            "/cameras/0/orthographic/ymag",
        ),
    ],
)
def test_bad_cameras(camera, loc) -> None:
    b = quad_builder()
    b.add("cameras", camera)
    b.scene(b.node(mesh=0))
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == loc


def lights_builder(lights: list[dict]) -> GltfBuilder:
    b = quad_builder()
    b.doc["extensionsUsed"] = ["KHR_lights_punctual"]
    b.doc["extensions"] = {"KHR_lights_punctual": {"lights": lights}}
    nodes = [b.node(mesh=0)]
    for i in range(len(lights)):
        nodes.append(
            b.node(
                extensions={"KHR_lights_punctual": {"light": i}},
                translation=[0, i, 5],
                rotation=[-math.sqrt(0.5), 0, 0, math.sqrt(0.5)],  # -90° about x: -Z → -Y
            )
        )
    b.scene(*nodes)
    return b


def test_punctual_lights() -> None:
    b = lights_builder(
        [
            {"type": "directional", "color": [1, 0.5, 0.25], "intensity": 3},
            {"type": "point", "range": 10},
            {"type": "spot", "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.6}},
            {"type": "spot", "spot": {}},
        ]
    )
    scene = load_gltf(b.glb())
    d, p, s, s_default = scene.lights
    assert d.type == "directional" and d.intensity == 3 and d.range is None
    np.testing.assert_array_equal(d.color, [1, 0.5, 0.25])
    assert p.type == "point" and p.intensity == 1 and p.range == 10
    np.testing.assert_array_equal(p.color, [1, 1, 1])
    assert (s.inner_cone, s.outer_cone) == (0.2, 0.6)
    assert (s_default.inner_cone, s_default.outer_cone) == (0.0, math.pi / 4)
    placed = scene.world_lights()
    assert [w.light for w in placed] == scene.lights
    np.testing.assert_allclose(placed[1].position, [0, 1, 5])
    np.testing.assert_allclose(placed[1].direction, [0, -1, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("light", "loc"),
    [
        ({"type": "area"}, "/extensions/KHR_lights_punctual/lights/0/type"),
        ({"type": "point", "intensity": -1}, "/extensions/KHR_lights_punctual/lights/0/intensity"),
        ({"type": "spot"}, "/extensions/KHR_lights_punctual/lights/0/spot"),
        (
            {"type": "spot", "spot": {"innerConeAngle": 0.7, "outerConeAngle": 0.5}},
            "/extensions/KHR_lights_punctual/lights/0/spot/innerConeAngle",
        ),
        (
            {"type": "spot", "spot": {"outerConeAngle": 2}},
            "/extensions/KHR_lights_punctual/lights/0/spot/outerConeAngle",
        ),
    ],
)
def test_bad_lights(light, loc) -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(lights_builder([light]).glb())
    assert err.value.errors[0]["loc"] == loc


def test_node_light_index_out_of_range() -> None:
    b = lights_builder([{"type": "point"}])
    b.doc["nodes"][1]["extensions"]["KHR_lights_punctual"]["light"] = 1
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/nodes/1/extensions/KHR_lights_punctual/light"


def test_required_extensions() -> None:
    b = quad_builder()
    b.scene(b.node(mesh=0))
    b.doc["extensionsUsed"] = ["KHR_materials_unlit", "MSFT_texture_dds", "X_fancy"]
    b.doc["extensionsRequired"] = ["KHR_materials_unlit", "MSFT_texture_dds"]
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.status == 422
    assert err.value.errors[0]["loc"] == "/extensionsRequired/1"
    assert "MSFT_texture_dds" in err.value.errors[0]["msg"]
    # only used (not required): ignored
    b.doc["extensionsRequired"] = ["KHR_materials_unlit"]
    b.doc["nodes"][0]["extensions"] = {"X_fancy": {"anything": 1}}
    scene = load_gltf(b.glb())
    assert scene.triangle_count == 2
    assert scene.warnings == [
        "extension MSFT_texture_dds is not supported; ignored",
        "extension X_fancy is not supported; ignored",
    ]


def test_asset_version() -> None:
    b = quad_builder()
    b.doc["asset"] = {"version": "1.0"}
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/asset/version"
    del b.doc["asset"]
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/asset"


def test_triangle_limits_stored_and_drawn() -> None:
    b = quad_builder()
    b.scene(*[b.node(mesh=0) for _ in range(3)])  # 2 stored, 6 drawn
    assert load_gltf(b.glb(), limits=Limits(max_triangles=6)).triangle_count == 6
    with pytest.raises(LimitError) as err:
        load_gltf(b.glb(), limits=Limits(max_triangles=5))
    assert err.value.errors[0]["loc"] == "/scenes/0"
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)  # 4 stored
    with pytest.raises(LimitError) as err:
        load_gltf(b.glb(), limits=Limits(max_triangles=3))
    assert err.value.errors[0]["loc"] == "/meshes/1/primitives/0"


def test_mesh_reference_out_of_range() -> None:
    b = quad_builder()
    b.scene(b.node(mesh=1))
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/nodes/0/mesh"


def test_wide_and_deep_hierarchies_load_in_linear_time() -> None:
    import time

    # 50,000 children of one node, and a chain 20,000 deep: no quadratic loops, no recursion
    b = quad_builder()
    wide = [b.node(mesh=0) for _ in range(50_000)]
    root = b.node(children=wide)
    chain = [b.node() for _ in range(20_000)]
    for parent, kid in zip(chain, chain[1:], strict=False):
        b.doc["nodes"][parent]["children"] = [kid]
    b.doc["nodes"][chain[-1]]["mesh"] = 0
    b.scene(root, chain[0])
    start = time.perf_counter()
    scene = load_gltf(b.gltf(), limits=Limits(max_triangles=200_000))
    assert time.perf_counter() - start < 5.0
    assert scene.triangle_count == 2 * 50_001
    deepest = dict(scene.walk())[chain[-1]]
    np.testing.assert_array_equal(deepest, np.eye(4))
