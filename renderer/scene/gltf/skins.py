"""glTF skins and animations → :class:`Skin` and :class:`Animation` (posed in
:mod:`renderer.scene.posing`)."""

from __future__ import annotations

import numpy as np

from renderer.errors import SceneError
from renderer.scene.gltf._json import child, get_enum, get_index, get_object, get_objects, get_str
from renderer.scene.gltf.accessors import AccessorReader
from renderer.scene.model import Animation, AnimationChannel, AnimationSampler, Mesh, Node, Skin

_INTERPOLATIONS = {k: k for k in ("LINEAR", "STEP", "CUBICSPLINE")}
_PATHS = {k: k for k in ("translation", "rotation", "scale", "weights")}
_PATH_TYPES = {"translation": "VEC3", "rotation": "VEC4", "scale": "VEC3", "weights": "SCALAR"}


def parse_skins(doc: dict, accessors: AccessorReader, nodes: list[Node]) -> list[Skin]:
    """Every skin: its joint nodes and (J, 4, 4) float64 inverse bind matrices (identity when
    the file gives none)."""
    skins = []
    for i, obj in enumerate(get_objects(doc, "skins", "")):
        loc = f"/skins/{i}"
        items = obj.get("joints")
        if not isinstance(items, list) or not items:
            raise SceneError(child(loc, "joints"), "must be a non-empty array of node indices")
        by_position = dict(enumerate(items))
        joints = [
            get_index(by_position, j, child(loc, "joints"), len(nodes), "nodes")
            for j in range(len(items))
        ]
        inverse_bind = np.broadcast_to(np.eye(4), (len(joints), 4, 4)).copy()
        index = get_index(obj, "inverseBindMatrices", loc, len(accessors.accessors), "accessors")
        if index is not None:
            kind, _, count, _ = accessors.info(index)
            if kind != "MAT4" or count < len(joints):
                raise SceneError(
                    child(loc, "inverseBindMatrices"),
                    f"accessor {index} must be MAT4 with {len(joints)} elements ({kind}, {count})",
                )
            values = accessors.read(index).astype(np.float64)[: len(joints)]
            if not np.all(np.isfinite(values)):
                raise SceneError(f"/accessors/{index}", "inverse bind matrices must be finite")
            inverse_bind = values.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
        skins.append(
            Skin(joints=joints, inverse_bind=inverse_bind, name=get_str(obj, "name", loc, ""))
        )
    return skins


def parse_animations(
    doc: dict, accessors: AccessorReader, nodes: list[Node], meshes: list[Mesh]
) -> list[Animation]:
    """Every animation's channels with their keyframes, checked (increasing finite times,
    output counts matching the inputs and the interpolation)."""
    animations = []
    for a, obj in enumerate(get_objects(doc, "animations", "")):
        loc = f"/animations/{a}"
        samplers = [
            parse_sampler(s, f"{loc}/samplers/{j}", accessors)
            for j, s in enumerate(get_objects(obj, "samplers", loc))
        ]
        channels = []
        for c, channel in enumerate(get_objects(obj, "channels", loc)):
            cloc = f"{loc}/channels/{c}"
            sampler_index = get_index(
                channel, "sampler", cloc, len(samplers), "samplers", required=True
            )
            target = get_object(channel, "target", cloc, required=True)
            tloc = child(cloc, "target")
            path = get_enum(target, "path", tloc, _PATHS)
            node = get_index(target, "node", tloc, len(nodes), "nodes")
            if node is None:
                continue  # a target without a node (an extension's) animates nothing we draw
            raw_times, raw_values, interpolation, sloc, output = samplers[sampler_index]
            kind = accessors.info(output)[0]
            if kind != _PATH_TYPES[path]:
                raise SceneError(
                    f"{sloc}/output",
                    f"accessor {output} is {kind}; {path} needs {_PATH_TYPES[path]}",
                )
            if path != "weights" and nodes[node].trs is None:
                raise SceneError(
                    child(tloc, "node"), f"node {node} has a matrix; animated nodes must use TRS"
                )
            width = raw_values.shape[1]
            if path == "weights":
                mesh = nodes[node].mesh
                width = _target_count(meshes[mesh]) if mesh is not None else 0
                if width == 0:
                    raise SceneError(child(tloc, "node"), f"node {node} has no morph targets")
            per_key = 3 if interpolation == "CUBICSPLINE" else 1
            expected = raw_times.size * per_key * width
            if raw_values.size != expected:
                raise SceneError(
                    f"{sloc}/output",
                    f"{raw_values.size} values; {raw_times.size} keys of {interpolation} "
                    f"{path} need {expected}",
                )
            values = raw_values.reshape(raw_times.size, per_key, width)
            values = values if per_key == 3 else values[:, 0]
            channels.append(
                AnimationChannel(node, path, AnimationSampler(raw_times, values, interpolation))
            )
        animations.append(Animation(name=get_str(obj, "name", loc, ""), channels=channels))
    return animations


def _target_count(mesh: Mesh) -> int:
    return max([mesh.weights.size] + [len(p.targets) for p in mesh.primitives])


def parse_sampler(obj: dict, loc: str, accessors: AccessorReader):
    """(times (K,) float64, values (K·n, C) float64, interpolation, loc, output accessor)."""
    count = len(accessors.accessors)
    input_index = get_index(obj, "input", loc, count, "accessors", required=True)
    output_index = get_index(obj, "output", loc, count, "accessors", required=True)
    interpolation = get_enum(obj, "interpolation", loc, _INTERPOLATIONS, "LINEAR")
    kind = accessors.info(input_index)[0]
    if kind != "SCALAR":
        raise SceneError(child(loc, "input"), f"accessor {input_index} must be SCALAR ({kind})")
    times = accessors.read(input_index)[:, 0].astype(np.float64)
    values = accessors.read(output_index).astype(np.float64)
    if times.size == 0:
        raise SceneError(child(loc, "input"), "an animation sampler needs at least one key")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise SceneError(
            f"/accessors/{input_index}", "keyframe times must be finite and increasing"
        )
    if not np.all(np.isfinite(values)):
        raise SceneError(f"/accessors/{output_index}", "keyframe values must be finite")
    return times, values, interpolation, loc, output_index
