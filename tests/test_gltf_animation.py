"""Skins, morph targets and animation sampling, against values computed by hand.

The skin: joint 0 at the origin, joint 1 its child at (0, 1, 0); the mesh's bind pose is the
joints' rest pose, so the inverse bind matrices are I and T(0, −1, 0). Rotating joint 1 by 90°
about +Z (x, y) → (−y, x) about its origin (0, 1, 0) takes a vertex at (0, 2, 0), fully
bound to joint 1, to (0, 1, 0) + Rz(90°)·(0, 1, 0) = (−1, 1, 0).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from renderer.errors import SceneError, SettingsError
from renderer.render import render
from renderer.scene.gltf import load_gltf
from renderer.scene.model import AnimationSampler
from renderer.scene.posing import pose_scene, sample, world_matrices
from renderer.settings import AnimationSettings, CameraSettings, RenderSettings
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, GltfBuilder

S45 = math.sin(math.pi / 4)  # the quaternion of 90° about z: (0, 0, sin 45°, cos 45°)


def posed_world_positions(scene, node: int) -> np.ndarray:
    """(V, 3) world positions of node ``node``'s first primitive."""
    world = world_matrices(scene.nodes)[node]
    p = scene.meshes[scene.nodes[node].mesh].primitives[0].positions.astype(np.float64)
    return p @ world[:3, :3].T + world[:3, 3]


def two_bone_skin(
    rotation=(0.0, 0.0, S45, S45), *, mesh_translation=(5.0, 0.0, 0.0)
) -> GltfBuilder:
    """Vertices (0, 2, 0) on joint 1, (0, 1.5, 0) half on each, (1, 0, 0) on joint 0; a third
    triangle corner for good measure. The mesh node sits at ``mesh_translation`` (ignored by
    skinning: inverse(global of the mesh node) × global(joint) × IBM, then the node's global)."""
    b = GltfBuilder()
    positions = np.array([[0, 2, 0], [0, 1.5, 0], [1, 0, 0]], np.float32)
    joints = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]], np.uint8)
    weights = np.array([[1, 0, 0, 0], [0.5, 0.5, 0, 0], [1, 0, 0, 0]], np.float32)
    b.mesh(positions, np.array([0, 1, 2], np.uint16), JOINTS_0=joints, WEIGHTS_0=weights)
    ibm = np.stack([np.eye(4), np.eye(4)]).astype(np.float32)
    ibm[1, 1, 3] = -1.0  # T(0, -1, 0), row-major here
    ibm_accessor = b.accessor(ibm.transpose(0, 2, 1).reshape(2, 16))  # column-major
    b.node(mesh=0, skin=0, translation=list(mesh_translation))  # node 0
    b.node(children=[2])  # node 1: joint 0
    b.node(translation=[0, 1, 0], rotation=list(rotation))  # node 2: joint 1
    b.add("skins", {"joints": [1, 2], "inverseBindMatrices": ibm_accessor})
    b.scene(0, 1)
    return b


def test_two_bone_skin_bent_90_degrees() -> None:
    scene = pose_scene(load_gltf(two_bone_skin().gltf()))
    world = posed_world_positions(scene, 0)
    # (0, 2, 0) → (−1, 1, 0); (0, 1.5, 0): ½·(0, 1.5, 0) + ½·((0, 1, 0) + Rz·(0, 0.5, 0))
    # = ½·(0, 1.5, 0) + ½·(−0.5, 1, 0) = (−0.25, 1.25, 0); (1, 0, 0) stays on joint 0.
    np.testing.assert_allclose(world, [[-1, 1, 0], [-0.25, 1.25, 0], [1, 0, 0]], atol=1e-6)


def test_skin_at_bind_pose_leaves_the_mesh_in_place() -> None:
    b = two_bone_skin(rotation=(0, 0, 0, 1), mesh_translation=(0, 0, 0))
    scene = pose_scene(load_gltf(b.gltf()))
    np.testing.assert_allclose(
        posed_world_positions(scene, 0), [[0, 2, 0], [0, 1.5, 0], [1, 0, 0]], atol=1e-6
    )


def test_skinned_normals_turn_with_the_joint() -> None:
    b = two_bone_skin(mesh_translation=(0, 0, 0))
    prim = b.doc["meshes"][0]["primitives"][0]
    prim["attributes"]["NORMAL"] = b.accessor(np.tile(np.float32([0, 1, 0]), (3, 1)))
    scene = pose_scene(load_gltf(b.gltf()))
    normals = scene.meshes[scene.nodes[0].mesh].primitives[0].normals
    # joint 1 turns +y to −x; the half-and-half vertex: (0, 1, 0) + (−1, 0, 0), normalized
    np.testing.assert_allclose(normals[0], [-1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(normals[1], [-S45, S45, 0], atol=1e-6)
    np.testing.assert_allclose(normals[2], [0, 1, 0], atol=1e-6)


def test_two_joint_sets_eight_influences() -> None:
    # JOINTS_1/WEIGHTS_1: vertex 0 split ¼ on joint 1 (set 0) and ¾ on joint 0 (set 1)
    b = two_bone_skin(mesh_translation=(0, 0, 0))
    attrs = b.doc["meshes"][0]["primitives"][0]["attributes"]
    attrs["WEIGHTS_0"] = b.accessor(
        np.array([[0.25, 0, 0, 0], [0.5, 0.5, 0, 0], [1, 0, 0, 0]], np.float32)
    )
    attrs["JOINTS_1"] = b.accessor(np.zeros((3, 4), np.uint16))
    attrs["WEIGHTS_1"] = b.accessor(np.array([[0.75, 0, 0, 0], [0] * 4, [0] * 4], np.float32))
    scene = pose_scene(load_gltf(b.gltf()))
    # ¼·(−1, 1, 0) + ¾·(0, 2, 0)
    np.testing.assert_allclose(posed_world_positions(scene, 0)[0], [-0.25, 1.75, 0], atol=1e-6)


def morph_quad(**mesh_fields) -> GltfBuilder:
    """A quad whose target 0 lifts vertex 2 by 2 in z and whose target 1 moves it +x by 1."""
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    lift = np.zeros((4, 3), np.float32)
    lift[2, 2] = 2
    shift = np.zeros((4, 3), np.float32)
    shift[2, 0] = 1
    b.doc["meshes"][0]["primitives"][0]["targets"] = [
        {"POSITION": b.accessor(lift)},
        {"POSITION": b.accessor(shift)},
    ]
    b.doc["meshes"][0].update(mesh_fields)
    return b


def test_node_weights_override_mesh_weights() -> None:
    b = morph_quad(weights=[1.0, 1.0])
    b.node(mesh=0, weights=[0.5, 0.0])
    b.node(mesh=0, translation=[3, 0, 0])  # shares the mesh, keeps the mesh weights
    b.scene(0, 1)
    scene = pose_scene(load_gltf(b.gltf()))
    p0 = scene.meshes[scene.nodes[0].mesh].primitives[0].positions
    p1 = scene.meshes[scene.nodes[1].mesh].primitives[0].positions
    np.testing.assert_allclose(p0[2], [1, 1, 1], atol=1e-6)  # (1, 1, 0) + ½·(0, 0, 2)
    np.testing.assert_allclose(p1[2], [2, 1, 2], atol=1e-6)  # the mesh weights 1, 1
    np.testing.assert_allclose(p0[:2], QUAD_POSITIONS[:2])
    assert scene.nodes[0].mesh != scene.nodes[1].mesh  # per-node geometry, not shared


def test_computed_normals_follow_the_morph() -> None:
    # lifting vertex 2 by 2 tilts triangle (0, 2, 3); normals are recomputed from the faces
    b = morph_quad()
    b.node(mesh=0, weights=[1.0, 0.0])
    b.scene(0)
    rest = load_gltf(b.gltf())
    np.testing.assert_allclose(rest.meshes[0].primitives[0].normals[3], [0, 0, 1], atol=1e-6)
    scene = pose_scene(rest)
    normal = scene.meshes[scene.nodes[0].mesh].primitives[0].normals[3]
    # vertex 3 = (−1, 1, 0) lies only on triangle (0, 2, 3): (0→2) × (0→3) = (2, 2, 2) × (0, 2, 0)
    expected = np.cross([2, 2, 2], [0, 2, 0])
    np.testing.assert_allclose(normal, expected / np.linalg.norm(expected), atol=1e-6)


# -- sampling ------------------------------------------------------------------------------


def test_step_linear_and_clamping() -> None:
    times = np.array([1.0, 2.0, 4.0])
    values = np.array([[0.0, 0, 0], [10, 0, 0], [10, 20, 0]])
    step = AnimationSampler(times, values, "STEP")
    linear = AnimationSampler(times, values, "LINEAR")
    assert sample(step, 1.99)[0] == 0.0 and sample(step, 2.0)[0] == 10.0
    np.testing.assert_allclose(sample(linear, 1.25), [2.5, 0, 0])
    np.testing.assert_allclose(sample(linear, 3.0), [10, 10, 0])  # halfway through [2, 4]
    np.testing.assert_allclose(sample(linear, -5.0), [0, 0, 0])  # before the first key
    np.testing.assert_allclose(sample(linear, 99.0), [10, 20, 0])  # after the last


def test_slerp_takes_the_shortest_arc() -> None:
    # 0° and 90° about z; the second key given as −q (the same rotation, the long way round
    # if interpolated naively): at u = 1/3 the rotation is 30° either way
    times = np.array([0.0, 3.0])
    values = np.array([[0, 0, 0, 1.0], [0, 0, -S45, -S45]])
    q = sample(AnimationSampler(times, values, "LINEAR"), 1.0, rotation=True)
    half = math.radians(30) / 2
    np.testing.assert_allclose(q, [0, 0, math.sin(half), math.cos(half)], atol=1e-12)


def test_cubicspline_hermite_value_by_hand() -> None:
    # keys t = 1, 3 (Δ = 2); v0 = 1, b0 (out-tangent) = 4; v1 = 5, a1 (in-tangent) = −2.
    # at t = 1.5: u = 0.25; h00 = 2u³−3u²+1 = 0.84375, h10 = u³−2u²+u = 0.140625,
    # h01 = −2u³+3u² = 0.15625, h11 = u³−u² = −0.046875:
    # p = 0.84375·1 + 2·0.140625·4 + 0.15625·5 + 2·(−0.046875)·(−2) = 2.9375
    times = np.array([1.0, 3.0])
    values = np.array([[[9.0], [1.0], [4.0]], [[-2.0], [5.0], [9.0]]])  # (a, v, b) per key
    cubic = AnimationSampler(times, values, "CUBICSPLINE")
    np.testing.assert_allclose(sample(cubic, 1.5), [2.9375])
    np.testing.assert_allclose(sample(cubic, 0.0), [1.0])
    np.testing.assert_allclose(sample(cubic, 3.0), [5.0])


def animated_skin(interpolation: str = "LINEAR") -> GltfBuilder:
    """The two-bone skin at rest, joint 1's rotation animated 0° → 90° over t = 0..2 s, and a
    second animation "lift" translating joint 0 by +1 in z at t = 1."""
    b = two_bone_skin(rotation=(0, 0, 0, 1), mesh_translation=(0, 0, 0))
    times = b.accessor(np.array([0.0, 2.0], np.float32))
    keys = np.array([[0, 0, 0, 1], [0, 0, S45, S45]], np.float32)
    if interpolation == "CUBICSPLINE":
        zero = np.zeros(4, np.float32)
        keys = np.array([zero, keys[0], zero, zero, keys[1], zero], np.float32)
    rot = b.accessor(keys)
    b.add(
        "animations",
        {
            "channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}],
            "samplers": [{"input": times, "output": rot, "interpolation": interpolation}],
        },
    )
    lift_times = b.accessor(np.array([1.0], np.float32))
    lift = b.accessor(np.array([[0, 0, 1]], np.float32))
    b.add(
        "animations",
        {
            "name": "lift",
            "channels": [{"sampler": 0, "target": {"node": 1, "path": "translation"}}],
            "samplers": [{"input": lift_times, "output": lift}],
        },
    )
    return b


def test_animation_rotates_the_joint_at_time_s() -> None:
    scene = load_gltf(animated_skin().gltf())
    half = pose_scene(scene, AnimationSettings(time_s=1.0))
    # t = 1: 45° about z about (0, 1, 0): (0, 2, 0) → (0, 1, 0) + (−sin 45°, cos 45°, 0)
    np.testing.assert_allclose(posed_world_positions(half, 0)[0], [-S45, 1 + S45, 0], atol=1e-6)
    end = pose_scene(scene, AnimationSettings(index=0, time_s=7.0))  # clamped to t = 2
    np.testing.assert_allclose(posed_world_positions(end, 0)[0], [-1, 1, 0], atol=1e-6)
    lifted = pose_scene(scene, AnimationSettings(name="lift", time_s=0.0))
    np.testing.assert_allclose(
        posed_world_positions(lifted, 0), [[0, 2, 1], [0, 1.5, 1], [1, 0, 1]], atol=1e-6
    )


def test_cubicspline_rotation_with_zero_tangents_is_smoothstep_then_normalized() -> None:
    # zero tangents: p(u) = (1 − s)·q0 + s·q1 with s = 3u² − 2u³; at t = 0.5 (u = ¼) s = 0.15625
    scene = load_gltf(animated_skin("CUBICSPLINE").gltf())
    posed = pose_scene(scene, AnimationSettings(time_s=0.5))
    s = 3 * 0.25**2 - 2 * 0.25**3
    q = (1 - s) * np.array([0, 0, 0, 1]) + s * np.array([0, 0, S45, S45])
    angle = 2 * math.atan2(q[2], q[3])
    expected = [-math.sin(angle), 1 + math.cos(angle), 0]
    np.testing.assert_allclose(posed_world_positions(posed, 0)[0], expected, atol=1e-6)


def test_animated_morph_weights() -> None:
    b = morph_quad()
    b.node(mesh=0)
    b.scene(0)
    times = b.accessor(np.array([0.0, 1.0], np.float32))
    weights = b.accessor(np.array([0, 0, 1, 0.5], np.float32))  # 2 keys × 2 targets
    b.add(
        "animations",
        {
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            "samplers": [{"input": times, "output": weights}],
        },
    )
    posed = pose_scene(load_gltf(b.gltf()), AnimationSettings(time_s=0.5))
    # weights (0.5, 0.25): (1, 1, 0) + 0.5·(0, 0, 2) + 0.25·(1, 0, 0)
    p = posed.meshes[posed.nodes[0].mesh].primitives[0].positions
    np.testing.assert_allclose(p[2], [1.25, 1, 1], atol=1e-6)


def test_render_of_an_animated_translation_moves_the_coverage() -> None:
    # the 2×2 quad at distance 5, tan(yfov/2) = 0.4: one world unit is 16 pixels of 64;
    # translated +0.5 in x at t = 1 (linear 0 → 1 over 2 s), its columns 16..47 become 24..55
    b = GltfBuilder()
    b.add("materials", {"extensions": {"KHR_materials_unlit": {}}})
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0)
    b.node(mesh=0, translation=[0, 0, 0])
    b.scene(0)
    times = b.accessor(np.array([0.0, 2.0], np.float32))
    moves = b.accessor(np.array([[0, 0, 0], [1, 0, 0]], np.float32))
    b.add(
        "animations",
        {
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
            "samplers": [{"input": times, "output": moves}],
        },
    )
    camera = CameraSettings(
        eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(2 * math.atan(0.4))
    )
    settings = RenderSettings(width=64, height=64, camera=camera, animation={"time_s": 1.0})
    result = render(load_gltf(b.glb()), settings)
    covered = result.color[..., 3] > 0
    assert covered.sum() == 32 * 32
    assert covered[16:48, 24:56].all()
    np.testing.assert_allclose(result.depth[16:48, 24:56], 5.0, rtol=1e-6)
    assert (result.labels[16:48, 24:56] == 1).all()


# -- bad input -----------------------------------------------------------------------------


def test_unknown_animation_names_the_setting() -> None:
    scene = load_gltf(animated_skin().gltf())
    with pytest.raises(SettingsError) as index_error:
        pose_scene(scene, AnimationSettings(index=5))
    assert index_error.value.errors[0]["loc"] == ["settings", "animation", "index"]
    with pytest.raises(SettingsError) as name_error:
        pose_scene(scene, AnimationSettings(name="walk"))
    assert name_error.value.errors[0]["loc"] == ["settings", "animation", "name"]
    assert "'lift'" in name_error.value.errors[0]["msg"]
    with pytest.raises(ValidationError):
        AnimationSettings(index=0, name="lift")


def test_decreasing_key_times_are_refused() -> None:
    b = animated_skin()
    b.doc["animations"][0]["samplers"][0]["input"] = b.accessor(np.array([2.0, 1.0], np.float32))
    with pytest.raises(SceneError) as error:
        load_gltf(b.gltf())
    assert "increasing" in error.value.errors[0]["msg"]
    assert error.value.errors[0]["loc"] == f"/accessors/{len(b.doc['accessors']) - 1}"


def test_an_animated_matrix_node_is_refused() -> None:
    b = animated_skin()
    b.doc["nodes"][2] = {"matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 1]}
    with pytest.raises(SceneError) as error:
        load_gltf(b.gltf())
    assert error.value.errors[0]["loc"] == "/animations/0/channels/0/target/node"


def test_wrong_output_count_is_refused() -> None:
    b = animated_skin()
    b.doc["animations"][0]["samplers"][0]["output"] = b.accessor(
        np.array([[0, 0, 0, 1]] * 3, np.float32)
    )
    with pytest.raises(SceneError) as error:
        load_gltf(b.gltf())
    assert error.value.errors[0]["loc"] == "/animations/0/samplers/0/output"


def test_joint_index_beyond_the_skin_is_refused() -> None:
    b = two_bone_skin()
    attrs = b.doc["meshes"][0]["primitives"][0]["attributes"]
    attrs["JOINTS_0"] = b.accessor(np.array([[7, 0, 0, 0]] * 3, np.uint8))
    with pytest.raises(SceneError) as error:
        load_gltf(b.gltf())
    assert error.value.errors[0]["loc"] == "/meshes/0/primitives/0/attributes/JOINTS_0"
    assert "joint 7" in error.value.errors[0]["msg"]
