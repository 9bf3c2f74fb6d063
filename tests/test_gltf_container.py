"""Containers and URIs: GLB structure, JSON text, data: URIs, supplied assets, and every way a
file can be malformed or reach outside the request (each a SceneError naming its path)."""

from __future__ import annotations

import base64
import json
import struct

import numpy as np
import pytest

from renderer.errors import SceneError
from renderer.scene.gltf import load_gltf
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, GltfBuilder, pack_glb


def quad() -> GltfBuilder:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    b.scene(b.node(mesh=0))
    return b


def loc_of(document, assets=None) -> str:
    with pytest.raises(SceneError) as err:
        load_gltf(document, assets)
    assert err.value.status == 422
    return err.value.errors[0]["loc"]


def test_same_scene_from_glb_data_uri_json_bytes_and_assets() -> None:
    b = quad()
    doc, assets = b.gltf_with_file("quad data.bin")
    doc["buffers"][0]["uri"] = "quad%20data.bin"
    loaded = [
        load_gltf(b.glb()),
        load_gltf(b.gltf()),
        load_gltf(json.dumps(b.gltf()).encode()),
        load_gltf(b"\xef\xbb\xbf" + json.dumps(b.gltf()).encode()),  # with a BOM
        load_gltf(doc, assets),
    ]
    for scene in loaded:
        prim = scene.meshes[0].primitives[0]
        np.testing.assert_array_equal(prim.positions, QUAD_POSITIONS)
        np.testing.assert_array_equal(prim.indices, [[0, 1, 2], [0, 2, 3]])


def test_non_base64_data_uri() -> None:
    b = quad()
    doc = b.gltf()
    raw = bytes(b.bin)
    doc["buffers"][0]["uri"] = "data:application/octet-stream," + "".join(f"%{c:02x}" for c in raw)
    prim = load_gltf(doc).meshes[0].primitives[0]
    np.testing.assert_array_equal(prim.positions, QUAD_POSITIONS)


def test_glb_without_bin_chunk_but_buffer_uri() -> None:
    b = quad()
    doc = b.gltf()
    glb = pack_glb(json.dumps(doc).encode(), None)
    assert load_gltf(glb).triangle_count == 2


def test_truncated_glb() -> None:
    data = quad().glb()
    assert loc_of(data[:8]) == "/glb/header"
    assert loc_of(data[:-4]) == "/glb/header/length"


def test_wrong_magic_is_not_json_either() -> None:
    data = bytearray(quad().glb())
    data[0:4] = b"glTX"
    assert loc_of(bytes(data)) == "/"


def test_wrong_version() -> None:
    data = bytearray(quad().glb())
    data[4:8] = struct.pack("<I", 1)
    with pytest.raises(SceneError) as err:
        load_gltf(bytes(data))
    assert err.value.errors[0]["loc"] == "/glb/header/version"
    assert "version 1" in err.value.errors[0]["msg"]


def test_chunk_length_past_the_end() -> None:
    data = bytearray(quad().glb())
    json_length = struct.unpack_from("<I", data, 12)[0]
    struct.pack_into("<I", data, 12, json_length + 10_000)
    assert loc_of(bytes(data)) == "/glb/chunks/0/chunkLength"
    data = bytearray(quad().glb())
    bin_at = 20 + json_length
    struct.pack_into("<I", data, bin_at, 2**31)
    assert loc_of(bytes(data)) == "/glb/chunks/1/chunkLength"


def test_first_chunk_must_be_json() -> None:
    data = bytearray(quad().glb())
    struct.pack_into("<I", data, 16, 0x004E4942)
    assert loc_of(bytes(data)) == "/glb/chunks/0/chunkType"


def test_invalid_json_in_glb_and_text() -> None:
    assert loc_of(pack_glb(b'{"asset": ', None)) == "/glb/chunks/0"
    with pytest.raises(SceneError, match="line 1 column"):
        load_gltf(b'{"asset": {"version": "2.0"},}')
    assert loc_of(b"[1, 2]") == "/"
    assert loc_of(b"\xff\xfe\x00garbage") == "/"
    assert loc_of(b"[" * 100_000) == "/"


def test_glb_bin_shorter_than_buffer() -> None:
    b = quad()
    doc = b._with_buffer(None)
    doc["buffers"][0]["byteLength"] = len(b.bin) + 64
    assert loc_of(pack_glb(json.dumps(doc).encode(), bytes(b.bin))) == "/buffers/0/byteLength"


def test_buffer_without_uri_outside_glb() -> None:
    doc = quad().gltf()
    del doc["buffers"][0]["uri"]
    assert loc_of(doc) == "/buffers/0/uri"


@pytest.mark.parametrize(
    "uri",
    [
        "../secret.bin",
        "dir/../../secret.bin",
        "/etc/passwd",
        "file:///etc/passwd",
        "http://example.com/x.bin",
        "https://example.com/x.bin",
        "C:/Windows/win.ini",
        "..%2Fsecret.bin",
        "\\\\server\\share\\x.bin",
        "missing.bin",
    ],
)
def test_uris_that_escape_or_are_not_supplied(uri) -> None:
    doc, assets = quad().gltf_with_file("scene.bin")
    doc["buffers"][0]["uri"] = uri
    # even when an asset is (maliciously) named like the URI, schemes and escapes are refused
    assets[uri] = assets["scene.bin"]
    if uri == "missing.bin":
        del assets[uri]
    assert loc_of(doc, assets) == "/buffers/0/uri"


def test_asset_names_match_exactly_no_directory_walking() -> None:
    doc, assets = quad().gltf_with_file("scene.bin")
    doc["buffers"][0]["uri"] = "sub/scene.bin"
    assert loc_of(doc, assets) == "/buffers/0/uri"
    assets["sub/scene.bin"] = assets["scene.bin"]
    assert load_gltf(doc, assets).triangle_count == 2


def test_bad_base64() -> None:
    doc = quad().gltf()
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64,@@@@"
    assert loc_of(doc) == "/buffers/0/uri"


def test_missing_image_asset() -> None:
    b = quad()
    b.add("images", {"uri": "wood.png"})
    b.add("textures", {"source": 0})
    b.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}})
    b.doc["meshes"][0]["primitives"][0]["material"] = 0
    assert loc_of(b.gltf()) == "/images/0/uri"


def test_index_out_of_range() -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, np.array([0, 1, 2, 0, 2, 4], np.uint16))
    b.scene(b.node(mesh=0))
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/meshes/0/primitives/0/indices"
    assert "index 4" in err.value.errors[0]["msg"]


def test_float_indices_refused() -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, np.array([0, 1, 2], np.float32))
    b.scene(b.node(mesh=0))
    assert loc_of(b.glb()) == "/meshes/0/primitives/0/indices"


@pytest.mark.parametrize(
    ("edit", "loc"),
    [
        (lambda d: d.update(meshes={}), "/meshes"),
        (lambda d: d["meshes"][0].update(primitives=[]), "/meshes/0/primitives"),
        (lambda d: d["meshes"][0]["primitives"][0].update(mode=9), "/meshes/0/primitives/0/mode"),
        (
            lambda d: d["meshes"][0]["primitives"][0].update(attributes=[]),
            "/meshes/0/primitives/0/attributes",
        ),
        (
            lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(POSITION=99),
            "/meshes/0/primitives/0/attributes/POSITION",
        ),
        (lambda d: d["accessors"][0].update(count=0), "/accessors/0/count"),
        (lambda d: d["accessors"][0].update(count="3"), "/accessors/0/count"),
        (lambda d: d["accessors"][0].update(bufferView=True), "/accessors/0/bufferView"),
        (lambda d: d["bufferViews"][0].update(buffer=3), "/bufferViews/0/buffer"),
        (lambda d: d["nodes"][0].update(matrix=[1, 0, 0]), "/nodes/0/matrix"),
        (
            lambda d: d["nodes"][0].update(translation=[0, 0, float("inf")]),
            "/nodes/0/translation/2",
        ),
        (lambda d: d["nodes"][0].update(rotation=[0, 0, 0, 0]), "/nodes/0/rotation"),
        (lambda d: d.update(extensionsRequired="KHR_x"), "/extensionsRequired"),
    ],
)
def test_malformed_documents(edit, loc) -> None:
    doc = quad().gltf()
    edit(doc)
    assert loc_of(doc) == loc


def test_skipped_primitive_without_positions() -> None:
    doc = quad().gltf()
    doc["meshes"][0]["primitives"][0]["attributes"] = {}
    scene = load_gltf(doc)
    assert scene.meshes[0].primitives == []
    assert scene.warnings == ["/meshes/0/primitives/0: no POSITION attribute; skipped"]


def test_glb_json_with_base64_image_uri_and_bin_chunk() -> None:
    # a GLB whose image is a data: URI while its geometry lives in the BIN chunk
    from tests.test_gltf_builder import QUAD_UVS, png_bytes

    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, TEXCOORD_0=QUAD_UVS)
    b.scene(b.node(mesh=0))
    png = png_bytes(np.zeros((2, 2, 3), np.uint8))
    b.add("images", {"uri": "data:image/png;base64," + base64.b64encode(png).decode()})
    b.add("textures", {"source": 0})
    b.add("materials", {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}})
    b.doc["meshes"][0]["primitives"][0]["material"] = 0
    ref = load_gltf(b.glb()).materials[0].textures["base_color"]
    assert ref.image.data == png


def test_glb_written_by_pygltflib() -> None:
    # an independent writer: pygltflib packs the GLB (header, chunk padding) its own way
    import pygltflib

    positions = QUAD_POSITIONS.tobytes()
    indices = QUAD_INDICES.tobytes()
    gltf = pygltflib.GLTF2(
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(mesh=0, translation=[0.0, 0.0, -2.0])],
        meshes=[
            pygltflib.Mesh(
                primitives=[
                    pygltflib.Primitive(
                        attributes=pygltflib.Attributes(POSITION=0), indices=1, mode=4
                    )
                ]
            )
        ],
        accessors=[
            pygltflib.Accessor(bufferView=0, componentType=5126, count=4, type="VEC3"),
            pygltflib.Accessor(bufferView=1, componentType=5123, count=6, type="SCALAR"),
        ],
        bufferViews=[
            pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=len(positions)),
            pygltflib.BufferView(buffer=0, byteOffset=len(positions), byteLength=len(indices)),
        ],
        buffers=[pygltflib.Buffer(byteLength=len(positions) + len(indices))],
    )
    gltf.set_binary_blob(positions + indices)
    scene = load_gltf(b"".join(gltf.save_to_bytes()))
    prim = scene.meshes[0].primitives[0]
    np.testing.assert_array_equal(prim.positions, QUAD_POSITIONS)
    np.testing.assert_array_equal(prim.indices, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(scene.nodes[0].matrix[:3, 3], [0, 0, -2])


def test_dot_segments_and_unpadded_base64() -> None:
    doc, assets = quad().gltf_with_file("scene.bin")
    doc["buffers"][0]["uri"] = "./scene.bin"
    assert load_gltf(doc, assets).triangle_count == 2
    b = quad()
    doc = b.gltf()
    padded = base64.b64encode(bytes(b.bin) + b"\x00").decode()  # 61 bytes: "==" padding
    assert padded.endswith("==")
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + padded.rstrip("=")
    assert load_gltf(doc).triangle_count == 2
