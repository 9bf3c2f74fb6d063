"""Accessor decoding: every component type, normalization, strides, interleaving, sparse
accessors, KHR_mesh_quantization, and the bounds checks that come before any read."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from renderer.errors import LimitError, SceneError
from renderer.scene.gltf import load_gltf
from renderer.settings import Limits
from tests.test_gltf_builder import GltfBuilder

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)


def one_triangle_doc(b: GltfBuilder, attributes: dict[str, int], position: int | None = None):
    """A document drawing one triangle with the given attribute accessors."""
    attrs = {"POSITION": position if position is not None else b.accessor(TRIANGLE)}
    attrs.update(attributes)
    b.add("meshes", {"primitives": [{"attributes": attrs}]})
    b.scene(b.node(mesh=0))
    return b


def load_prim(b: GltfBuilder, *, glb: bool = True, **kw):
    scene = load_gltf(b.glb() if glb else b.gltf(), **kw)
    return scene.meshes[0].primitives[0]


@pytest.mark.parametrize(
    ("dtype", "raw", "expected"),
    [
        (np.int8, [-128, -127, 0, 127], [-1.0, -1.0, 0.0, 1.0]),
        (np.uint8, [0, 51, 255, 255], [0.0, 0.2, 1.0, 1.0]),
        (np.int16, [-32768, -32767, 0, 32767], [-1.0, -1.0, 0.0, 1.0]),
        (np.uint16, [0, 13107, 65535, 65535], [0.0, 0.2, 1.0, 1.0]),
    ],
)
def test_normalized_integer_colours(dtype, raw, expected) -> None:
    # glTF §3.11: f = max(c / (2^(b-1) - 1), -1) for signed, c / (2^b - 1) for unsigned
    b = GltfBuilder()
    colours = np.array([raw, raw, raw], dtype)
    prim = load_prim(one_triangle_doc(b, {"COLOR_0": b.accessor(colours, normalized=True)}))
    assert prim.colors.dtype == np.float32
    np.testing.assert_allclose(prim.colors, np.array([expected] * 3), rtol=0, atol=1e-7)


def test_colour_vec3_gets_alpha_one_and_float_kept() -> None:
    b = GltfBuilder()
    rgb = np.array([[0.1, 0.2, 0.3], [1, 0, 0], [0, 0.5, 1]], np.float32)
    prim = load_prim(one_triangle_doc(b, {"COLOR_0": b.accessor(rgb)}))
    np.testing.assert_array_equal(prim.colors[:, :3], rgb)
    np.testing.assert_array_equal(prim.colors[:, 3], [1, 1, 1])


@pytest.mark.parametrize("dtype", [np.int8, np.uint8, np.int16, np.uint16, np.float32])
def test_unnormalized_positions_every_component_type(dtype) -> None:
    # KHR_mesh_quantization allows integer positions; their values are used as they are
    b = GltfBuilder()
    b.doc["extensionsRequired"] = b.doc["extensionsUsed"] = ["KHR_mesh_quantization"]
    positions = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 7]], dtype)
    b.add("meshes", {"primitives": [{"attributes": {"POSITION": b.accessor(positions)}}]})
    b.scene(b.node(mesh=0, scale=[0.01, 0.01, 0.01]))
    scene = load_gltf(b.glb())
    prim = scene.meshes[0].primitives[0]
    assert prim.positions.dtype == np.float32
    np.testing.assert_array_equal(prim.positions, positions.astype(np.float32))
    np.testing.assert_array_equal(np.diag(scene.nodes[0].matrix), [0.01, 0.01, 0.01, 1])


def test_quantized_normalized_texcoords_and_normals() -> None:
    b = GltfBuilder()
    b.doc["extensionsRequired"] = b.doc["extensionsUsed"] = ["KHR_mesh_quantization"]
    uv = np.array([[0, 0], [65535, 0], [0, 32768]], np.uint16)
    normals = np.array([[0, 0, 127], [0, 0, 127], [0, -127, 0]], np.int8)
    prim = load_prim(
        one_triangle_doc(
            b,
            {
                "TEXCOORD_0": b.accessor(uv, normalized=True),
                "NORMAL": b.accessor(normals, normalized=True),
            },
        )
    )
    np.testing.assert_allclose(prim.uvs[0], [[0, 0], [1, 0], [0, 32768 / 65535]], atol=1e-7)
    np.testing.assert_array_equal(prim.normals, [[0, 0, 1], [0, 0, 1], [0, -1, 0]])


@pytest.mark.parametrize(
    ("dtype", "ctype"), [(np.uint8, 5121), (np.uint16, 5123), (np.uint32, 5125)]
)
def test_index_component_types(dtype, ctype) -> None:
    b = GltfBuilder()
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    b.mesh(
        positions,
        np.array([0, 1, 2, 0, 2, 3], dtype),
        NORMAL=np.tile([0, 0, 1], (4, 1)).astype(np.float32),
    )
    b.scene(b.node(mesh=0))
    index_accessor = b.doc["meshes"][0]["primitives"][0]["indices"]
    assert b.doc["accessors"][index_accessor]["componentType"] == ctype
    prim = load_gltf(b.glb()).meshes[0].primitives[0]
    assert prim.indices.dtype == np.int64
    np.testing.assert_array_equal(prim.indices, [[0, 1, 2], [0, 2, 3]])


def test_interleaved_positions_and_normals_with_byte_stride() -> None:
    # 3 vertices × (position xyz f32, normal xyz f32) = 24-byte stride, like BoxInterleaved
    normals = np.array([[0, 0, 1], [0, 1, 0], [1, 0, 0]], np.float32)
    block = np.concatenate([TRIANGLE, normals], axis=1).tobytes()
    b = GltfBuilder()
    view = b.view(block, stride=24)
    pos = b.add(
        "accessors", {"bufferView": view, "componentType": 5126, "count": 3, "type": "VEC3"}
    )
    nrm = b.add(
        "accessors",
        {"bufferView": view, "byteOffset": 12, "componentType": 5126, "count": 3, "type": "VEC3"},
    )
    prim = load_prim(one_triangle_doc(b, {"NORMAL": nrm}, position=pos))
    np.testing.assert_array_equal(prim.positions, TRIANGLE)
    np.testing.assert_array_equal(prim.normals, normals)


def test_strided_byte_texcoords_with_padding() -> None:
    # u8 VEC2 texcoords every 4 bytes (2 bytes of padding), normalized, at byteOffset 0
    raw = bytes([0, 255, 9, 9, 255, 0, 9, 9, 51, 102, 9, 9])
    b = GltfBuilder()
    view = b.view(raw, stride=4)
    uv = b.add(
        "accessors",
        {"bufferView": view, "componentType": 5121, "normalized": True, "count": 3, "type": "VEC2"},
    )
    prim = load_prim(one_triangle_doc(b, {"TEXCOORD_0": uv}))
    np.testing.assert_allclose(prim.uvs[0], [[0, 1], [1, 0], [0.2, 0.4]], atol=1e-7)


def test_accessor_byte_offset_inside_view() -> None:
    b = GltfBuilder()
    data = np.concatenate([np.full((2, 3), 9.0, np.float32), TRIANGLE]).tobytes()
    view = b.view(data)
    pos = b.add(
        "accessors",
        {"bufferView": view, "byteOffset": 24, "componentType": 5126, "count": 3, "type": "VEC3"},
    )
    prim = load_prim(one_triangle_doc(b, {}, position=pos))
    np.testing.assert_array_equal(prim.positions, TRIANGLE)


def sparse_doc(with_base: bool) -> GltfBuilder:
    """4 positions; sparse replaces elements 1 and 3 (u16 indices, f32 values)."""
    b = GltfBuilder()
    base = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    iview = b.view(struct.pack("<HH", 1, 3))
    vview = b.view(np.array([[5, 0, 0], [0, 7, 1]], np.float32).tobytes())
    acc = {
        "componentType": 5126,
        "count": 4,
        "type": "VEC3",
        "sparse": {
            "count": 2,
            "indices": {"bufferView": iview, "componentType": 5123},
            "values": {"bufferView": vview},
        },
    }
    if with_base:
        acc["bufferView"] = b.view(base.tobytes())
    pos = b.add("accessors", acc)
    indices = b.accessor(np.array([0, 1, 2, 0, 2, 3], np.uint8))
    b.add("meshes", {"primitives": [{"attributes": {"POSITION": pos}, "indices": indices}]})
    b.scene(b.node(mesh=0))
    return b


def test_sparse_accessor_over_a_buffer_view() -> None:
    prim = load_prim(sparse_doc(True), glb=False)
    np.testing.assert_array_equal(prim.positions, [[0, 0, 0], [5, 0, 0], [1, 1, 0], [0, 7, 1]])


def test_sparse_accessor_without_buffer_view_starts_from_zeros() -> None:
    prim = load_prim(sparse_doc(False))
    np.testing.assert_array_equal(prim.positions, [[0, 0, 0], [5, 0, 0], [0, 0, 0], [0, 7, 1]])


def test_sparse_index_out_of_range() -> None:
    b = sparse_doc(True)
    b.bin[0:4] = struct.pack("<HH", 1, 4)
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/accessors/0/sparse/indices"


def test_sparse_indices_must_increase() -> None:
    b = sparse_doc(True)
    b.bin[0:4] = struct.pack("<HH", 3, 1)
    with pytest.raises(SceneError, match="strictly increasing"):
        load_gltf(b.glb())


def test_accessor_past_its_buffer_view() -> None:
    b = GltfBuilder()
    one_triangle_doc(b, {})
    b.doc["accessors"][0]["count"] = 4  # 4 × 12 bytes > the 36-byte view
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/accessors/0/count"
    assert "48 bytes" in err.value.errors[0]["msg"]


def test_byte_offset_pushes_accessor_past_view() -> None:
    b = GltfBuilder()
    one_triangle_doc(b, {})
    b.doc["accessors"][0]["byteOffset"] = 4
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/accessors/0/count"


def test_buffer_view_past_its_buffer() -> None:
    b = GltfBuilder()
    one_triangle_doc(b, {})
    b.doc["bufferViews"][0]["byteLength"] = 40
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/bufferViews/0/byteLength"


def test_buffer_byte_length_over_its_data() -> None:
    b = GltfBuilder()
    one_triangle_doc(b, {})
    doc = b.gltf()
    doc["buffers"][0]["byteLength"] = 100
    with pytest.raises(SceneError) as err:
        load_gltf(doc)
    assert err.value.errors[0]["loc"] == "/buffers/0/byteLength"


def test_stride_smaller_than_element() -> None:
    b = GltfBuilder()
    one_triangle_doc(b, {})
    b.doc["bufferViews"][0]["byteStride"] = 8
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/bufferViews/0/byteStride"


def test_bad_component_type_and_type() -> None:
    for field, value in [("componentType", 5124), ("type", "VEC5")]:
        b = GltfBuilder()
        one_triangle_doc(b, {})
        b.doc["accessors"][0][field] = value
        with pytest.raises(SceneError) as err:
            load_gltf(b.glb())
        assert err.value.errors[0]["loc"] == f"/accessors/0/{field}"


def test_position_of_wrong_type() -> None:
    b = GltfBuilder()
    pos = b.accessor(np.zeros((3, 2), np.float32))
    one_triangle_doc(b, {}, position=pos)
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/meshes/0/primitives/0/attributes/POSITION"


def test_attribute_count_mismatch() -> None:
    b = GltfBuilder()
    one_triangle_doc(b, {"NORMAL": b.accessor(np.zeros((4, 3), np.float32))})
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/meshes/0/primitives/0/attributes/NORMAL"


def test_non_finite_positions() -> None:
    b = GltfBuilder()
    bad = TRIANGLE.copy()
    bad[1, 1] = np.nan
    one_triangle_doc(b, {}, position=b.accessor(bad))
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/accessors/0"


def test_huge_count_without_buffer_view_is_a_limit() -> None:
    # an accessor with no bufferView is all zeros: its count must not allocate unbounded memory
    b = GltfBuilder()
    pos = b.add("accessors", {"componentType": 5126, "count": 10**12, "type": "VEC3"})
    one_triangle_doc(b, {}, position=pos)
    with pytest.raises(LimitError) as err:
        load_gltf(b.glb(), limits=Limits(max_triangles=1000))
    assert err.value.errors[0]["loc"] == "/accessors/0/count"
    assert err.value.status == 413


def test_unnormalized_integer_colours_are_read_as_normalized_with_a_warning() -> None:
    b = GltfBuilder()
    colours = np.array([[255, 0, 51], [0, 255, 0], [0, 0, 255]], np.uint8)
    scene = load_gltf(one_triangle_doc(b, {"COLOR_0": b.accessor(colours)}).glb())
    prim = scene.meshes[0].primitives[0]
    np.testing.assert_allclose(prim.colors, [[1, 0, 0.2, 1], [0, 1, 0, 1], [0, 0, 1, 1]], atol=1e-7)
    assert scene.warnings == [
        "/meshes/0/primitives/0/attributes/COLOR_0: integer colours read as normalized"
    ]


def test_matrix_accessors_skip_column_padding() -> None:
    # glTF §3.6.2.4: MAT3 of bytes puts each 3-byte column on a 4-byte boundary (12 bytes per
    # element); MAT2 of shorts needs none (4-byte columns)
    from renderer.scene.gltf.accessors import AccessorReader
    from renderer.scene.gltf.container import BufferSource, Container

    mat3 = bytes(
        [1, 2, 3, 0, 4, 5, 6, 0, 7, 8, 9, 0] + [10, 11, 12, 0, 13, 14, 15, 0, 16, 17, 18, 0]
    )
    mat2 = struct.pack("<4h", -1, 2, -3, 4)
    b = GltfBuilder()
    v3, v2 = b.view(mat3), b.view(mat2)
    b.add("accessors", {"bufferView": v3, "componentType": 5121, "count": 2, "type": "MAT3"})
    b.add("accessors", {"bufferView": v2, "componentType": 5122, "count": 1, "type": "MAT2"})
    doc = b.gltf_with_file()[0]
    doc["buffers"][0].pop("uri")
    container = Container(doc, bytes(b.bin))
    reader = AccessorReader(doc, BufferSource(doc["buffers"], container, {}), max_elements=100)
    np.testing.assert_array_equal(
        reader.read(0), [[1, 2, 3, 4, 5, 6, 7, 8, 9], [10, 11, 12, 13, 14, 15, 16, 17, 18]]
    )
    np.testing.assert_array_equal(reader.read(1, as_float=False), [[-1, 2, -3, 4]])


def test_normal_map_on_second_uv_set_via_texture_transform() -> None:
    # the KHR_texture_transform texCoord override picks the uv set used for the tangents
    from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, QUAD_UVS, png_bytes

    b = GltfBuilder()
    tex = b.texture(png_bytes(np.full((2, 2, 3), 128)))
    transform = {"KHR_texture_transform": {"texCoord": 1}}
    b.add("materials", {"normalTexture": {"index": tex, "extensions": transform}})
    swapped = QUAD_UVS[:, ::-1].copy()  # u along −y, v along +x: T = −ŷ, −∂P/∂v = −x̂
    b.mesh(
        QUAD_POSITIONS,
        QUAD_INDICES,
        material=0,
        NORMAL=np.tile([0, 0, 1], (4, 1)).astype(np.float32),
        TEXCOORD_0=QUAD_UVS,
        TEXCOORD_1=swapped,
    )
    b.scene(b.node(mesh=0))
    prim = load_gltf(b.glb()).meshes[0].primitives[0]
    # cross(ẑ, −ŷ) = +x̂, opposite to −x̂: w = −1
    np.testing.assert_allclose(prim.tangents, np.tile([0, -1, 0, -1], (4, 1)), atol=1e-6)


def test_total_decoded_elements_are_bounded() -> None:
    # 40 primitives each reading the same 1000-vertex view through a 3-index list: few
    # triangles, but 40 000 decoded vertices; with max_triangles 100 the budget is
    # 8 × (3 × 100 + 2) = 2416 elements
    b = GltfBuilder()
    view = b.view(np.zeros((1000, 3), np.float32).tobytes())
    tri = b.accessor(np.array([0, 1, 2], np.uint8))
    prims = []
    for _ in range(40):
        pos = b.add(
            "accessors", {"bufferView": view, "componentType": 5126, "count": 300, "type": "VEC3"}
        )
        prims.append({"attributes": {"POSITION": pos}, "indices": tri})
    b.add("meshes", {"primitives": prims})
    b.scene(b.node(mesh=0))
    with pytest.raises(LimitError) as err:
        load_gltf(b.glb(), limits=Limits(max_triangles=100))
    # the 9th position accessor (index 9; index 0 holds the indices): 3 + 9 × 300 > 2416
    assert err.value.errors[0]["loc"] == "/accessors/9/count"
    assert load_gltf(b.glb()).meshes[0].primitives[0].positions.shape == (300, 3)
