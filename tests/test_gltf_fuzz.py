"""Malformed input never crashes the importer: random corruptions of a valid GLB and of its
JSON either load or raise RenderInputError (SceneError 422 / LimitError 413), nothing else."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from renderer.errors import RenderInputError
from renderer.scene.gltf import load_gltf
from renderer.settings import Limits
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, QUAD_UVS, GltfBuilder, png_bytes


def sample_builder() -> GltfBuilder:
    b = GltfBuilder()
    tex = b.texture(png_bytes(np.full((4, 4, 3), 200)), {"wrapS": 33071})
    b.add(
        "materials",
        {
            "pbrMetallicRoughness": {"baseColorTexture": {"index": tex}},
            "normalTexture": {"index": tex},
        },
    )
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0, TEXCOORD_0=QUAD_UVS)
    b.add("cameras", {"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1}})
    b.scene(
        b.node(mesh=0, children=[1]),
    )
    b.node(camera=0, translation=[0, 0, 3])
    return b


GLB = sample_builder().glb()
DOC = sample_builder().gltf()
LIMITS = Limits(max_triangles=10_000, max_texture_pixels=1 << 16)


def load_or_input_error(document) -> None:
    try:
        load_gltf(document, limits=LIMITS)
    except RenderInputError as exc:
        assert exc.errors[0]["loc"]
        assert 400 <= exc.status < 500


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(st.integers(0, len(GLB) - 1), st.integers(0, 255)), min_size=1, max_size=8)
)
def test_byte_corruptions_of_a_glb(edits) -> None:
    data = bytearray(GLB)
    for position, value in edits:
        data[position] = value
    load_or_input_error(bytes(data))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, len(GLB)))
def test_truncations_of_a_glb(length) -> None:
    load_or_input_error(GLB[:length])


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**40), 2**40)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4)
    ),
    max_leaves=8,
)


def json_paths(value, prefix=()):
    """Every (path) to a value inside the document, for picking one to replace."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from json_paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from json_paths(v, prefix + (i,))


PATHS = [p for p in json_paths(DOC) if p and p[0] != "buffers"]


@settings(max_examples=400, deadline=None)
@given(
    st.sampled_from(PATHS), JSON_VALUES, st.sampled_from([-1, 0, 1, 2, 3, 4, 5, 7, 2**31, 10**9])
)
def test_json_value_replacements(path, value, small_int) -> None:
    doc = json.loads(json.dumps(DOC))
    target = doc
    for key in path[:-1]:
        target = target[key]
    # half the time an integer near valid indices, which reaches deeper code than random JSON
    target[path[-1]] = small_int if isinstance(value, bool) else value
    load_or_input_error(doc)
