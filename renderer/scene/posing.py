"""Posing a scene before drawing: glTF animation sampling, morph targets and skins.

``pose_scene`` is a pure function Scene → Scene: it samples the chosen animation at a time
(translation, rotation, scale, weights; STEP, LINEAR with slerp for rotations, CUBICSPLINE),
recomputes the node matrices, and gives every skinned or re-weighted mesh node its own posed
copy of the mesh (per-node geometry, never shared or instanced). Vectorized over vertices.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from renderer.errors import SettingsError
from renderer.scene.meshops import normalize_rows, smooth_normals, trs_matrix
from renderer.scene.model import Animation, AnimationSampler, Mesh, Node, Primitive, Scene
from renderer.settings import AnimationSettings


def sample(sampler: AnimationSampler, time_s: float, *, rotation: bool = False) -> np.ndarray:
    """The sampler's value at ``time_s``, (C,) float64, clamped to the first and last keys.

    LINEAR rotations are slerped along the shortest arc; CUBICSPLINE is the glTF spec's
    Hermite spline p(u) = (2u³−3u²+1) v_k + Δ (u³−2u²+u) b_k + (−2u³+3u²) v_k+1 + Δ (u³−u²) a_k+1
    with Δ = t_k+1 − t_k, b the out-tangents and a the in-tangents; rotations are normalized.
    """
    times = sampler.times
    cubic = sampler.interpolation == "CUBICSPLINE"
    values = sampler.values[:, 1] if cubic else sampler.values
    if time_s <= times[0] or times.size == 1:
        return _unit(values[0]) if rotation else values[0].copy()
    if time_s >= times[-1]:
        return _unit(values[-1]) if rotation else values[-1].copy()
    k = int(np.searchsorted(times, time_s, side="right")) - 1
    delta = float(times[k + 1] - times[k])
    u = (time_s - float(times[k])) / delta
    if sampler.interpolation == "STEP":
        return values[k].copy()
    if sampler.interpolation == "LINEAR":
        if rotation:
            return slerp(values[k], values[k + 1], u)
        return (1.0 - u) * values[k] + u * values[k + 1]
    u2, u3 = u * u, u * u * u
    out_tangent = sampler.values[k, 2]
    in_tangent = sampler.values[k + 1, 0]
    value = (
        (2 * u3 - 3 * u2 + 1) * values[k]
        + delta * (u3 - 2 * u2 + u) * out_tangent
        + (-2 * u3 + 3 * u2) * values[k + 1]
        + delta * (u3 - u2) * in_tangent
    )
    return _unit(value) if rotation else value


def slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (4,) along the shorter arc."""
    a, b = _unit(a), _unit(b)
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:  # nearly parallel: lerp avoids dividing by sin θ ≈ 0
        return _unit((1.0 - u) * a + u * b)
    theta = np.arccos(dot)
    return (np.sin((1.0 - u) * theta) * a + np.sin(u * theta) * b) / np.sin(theta)


def _unit(q: np.ndarray) -> np.ndarray:
    length = float(np.linalg.norm(q))
    return q / length if length > 0 else q.copy()


def find_animation(scene: Scene, choice: AnimationSettings) -> Animation:
    """The animation ``choice`` names (by index, by name, else the first).

    Raises:
        SettingsError: no such animation (loc ``["settings", "animation", "index" | "name"]``).
    """
    if choice.name is not None:
        for animation in scene.animations:
            if animation.name == choice.name:
                return animation
        names = ", ".join(repr(a.name) for a in scene.animations if a.name) or "none named"
        raise SettingsError(
            ["settings", "animation", "name"], f"no animation named {choice.name!r} ({names})"
        )
    index = choice.index or 0
    if index >= len(scene.animations):
        raise SettingsError(
            ["settings", "animation", "index"],
            f"the file has {len(scene.animations)} animations; no animation {index}",
        )
    return scene.animations[index]


def pose_scene(scene: Scene, animation: AnimationSettings | None = None) -> Scene:
    """The scene posed: ``animation`` sampled (None: the rest pose), skins and morph weights
    applied. A scene with nothing to pose is returned as is."""
    overrides: dict[int, dict[str, np.ndarray]] = {}
    if animation is not None:
        chosen = find_animation(scene, animation)
        for channel in chosen.channels:
            value = sample(channel.sampler, animation.time_s, rotation=channel.path == "rotation")
            overrides.setdefault(channel.node, {})[channel.path] = value
    posed_nodes = any(n.skin is not None or n.weights is not None for n in scene.nodes)
    if not overrides and not posed_nodes:
        return scene
    nodes = [replace(n, children=list(n.children)) for n in scene.nodes]
    for index, props in overrides.items():
        node = nodes[index]
        if node.trs is not None and props.keys() - {"weights"}:
            t, r, s = node.trs
            node.trs = (
                props.get("translation", t),
                props.get("rotation", r),
                props.get("scale", s),
            )
            node.matrix = trs_matrix(*node.trs)
        if "weights" in props:
            node.weights = props["weights"]
    world = world_matrices(nodes)
    meshes = list(scene.meshes)
    for index, node in enumerate(nodes):
        if node.mesh is None or (node.skin is None and node.weights is None):
            continue
        mesh = scene.meshes[node.mesh]
        weights = node.weights if node.weights is not None else mesh.weights
        joint_matrices = None
        if node.skin is not None:
            skin = scene.skins[node.skin]
            joint_world = np.stack([world[j] for j in skin.joints]) if skin.joints else None
            joint_matrices = np.linalg.inv(world[index]) @ joint_world @ skin.inverse_bind
        primitives = [
            pose_primitive(p, weights - _padded(mesh.weights, len(p.targets)), joint_matrices)
            for p in mesh.primitives
        ]
        meshes.append(Mesh(name=mesh.name, primitives=primitives, weights=np.asarray(weights)))
        node.mesh = len(meshes) - 1
    return replace(scene, nodes=nodes, meshes=meshes)


def _padded(weights: np.ndarray, count: int) -> np.ndarray:
    out = np.zeros(count, np.float64)
    out[: min(count, weights.size)] = weights[:count]
    return out


def world_matrices(nodes: list[Node]) -> list[np.ndarray]:
    """(4, 4) float64 world matrix of every node (joints may lie outside the drawn scene)."""
    world: list[np.ndarray | None] = [None] * len(nodes)
    has_parent = {c for n in nodes for c in n.children}
    stack = [(i, np.eye(4)) for i in range(len(nodes)) if i not in has_parent]
    while stack:
        index, parent = stack.pop()
        world[index] = parent @ nodes[index].matrix
        stack.extend((c, world[index]) for c in nodes[index].children)
    return [w if w is not None else np.eye(4) for w in world]


def pose_primitive(
    prim: Primitive, weight_change: np.ndarray, joint_matrices: np.ndarray | None
) -> Primitive:
    """``prim`` with its morph weights moved by ``weight_change`` (W,) and skinned by
    ``joint_matrices`` (J, 4, 4) (None: not skinned); positions, normals and tangents float32."""
    positions = prim.positions.astype(np.float64)
    normals = None if prim.normals is None else prim.normals.astype(np.float64)
    tangents = None if prim.tangents is None else prim.tangents.astype(np.float64)
    for target, w in zip(prim.targets, weight_change[: len(prim.targets)], strict=False):
        if w == 0.0:
            continue
        if "POSITION" in target:
            positions += w * target["POSITION"]
        if "NORMAL" in target and normals is not None:
            normals += w * target["NORMAL"]
        if "TANGENT" in target and tangents is not None:
            tangents[:, :3] += w * target["TANGENT"]
    if joint_matrices is not None and prim.joints:
        joints = np.concatenate(prim.joints, axis=1)
        weights = np.concatenate(prim.weights, axis=1).astype(np.float64)
        positions, normals, tangents = skin_vertices(
            joint_matrices, joints, weights, positions, normals, tangents
        )
    if prim.computed_normals:
        normals = smooth_normals(positions, prim.indices)
    elif normals is not None:
        normals = normalize_rows(normals)
    if tangents is not None:
        tangents[:, :3] = normalize_rows(tangents[:, :3])
    return replace(
        prim,
        positions=np.ascontiguousarray(positions, np.float32),
        normals=None if normals is None else np.ascontiguousarray(normals, np.float32),
        tangents=None if tangents is None else np.ascontiguousarray(tangents, np.float32),
        joints=[],
        weights=[],
        targets=[],
    )


SKIN_CHUNK = 65536
"""Vertices skinned at a time: the (chunk, 4+, 4, 4) gathered joint matrices stay small."""


def skin_vertices(
    joint_matrices: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    positions: np.ndarray,
    normals: np.ndarray | None,
    tangents: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Linear blend skinning: each vertex by Σ_i weights[v, i] × joint_matrices[joints[v, i]].

    Args:
        joint_matrices: (J, 4, 4) float64.
        joints: (V, K) int64 joint indices, K = 4 × the number of JOINTS_n sets.
        weights: (V, K) float64.
        positions: (V, 3) float64; normals (V, 3) and tangents (V, 4) float64 or None.

    Returns:
        New (positions, normals, tangents); normals by the cofactor (inverse transpose) of
        each vertex's 3×3 part (unnormalized), tangents by the 3×3 part itself.
    """
    positions = positions.copy()
    normals = None if normals is None else normals.copy()
    tangents = None if tangents is None else tangents.copy()
    for start in range(0, positions.shape[0], SKIN_CHUNK):
        rows = slice(start, start + SKIN_CHUNK)
        skin = np.einsum("vk,vkab->vab", weights[rows], joint_matrices[joints[rows]])
        linear = skin[:, :3, :3]
        positions[rows] = np.einsum("vab,vb->va", linear, positions[rows]) + skin[:, :3, 3]
        if normals is not None:
            c0, c1, c2 = linear[:, :, 0], linear[:, :, 1], linear[:, :, 2]
            n = normals[rows]
            normals[rows] = (
                np.cross(c1, c2) * n[:, :1]
                + np.cross(c2, c0) * n[:, 1:2]
                + np.cross(c0, c1) * n[:, 2:]
            )
        if tangents is not None:
            tangents[rows, :3] = np.einsum("vab,vb->va", linear, tangents[rows, :3])
    return positions, normals, tangents
