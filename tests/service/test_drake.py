"""Drake's ``POST /render`` protocol with the form Drake's ``RenderEngineGltfClient`` sends,
reproduced byte for byte (field order, six-decimal numbers, file name and type; see
shared/drake/PROTOCOL.md), and replies checked as that client reads them.

Scene (Drake's camera node at the origin, glTF convention): quad A (side 1) at 2 m, quad B
(side 2) at 5 m to the right, quad C (side 0.08) at 0.3 m up-left. Intrinsics fx = 50,
fy = 45, cx = 30.5, cy = 25 (off-centre, fx ≠ fy) for a 64 × 48 image: a camera-frame point
(X, Y, Z) (+Y down) lands on u = fx X / Z + cx, v = fy Y / Z + cy.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import re
import uuid

import numpy as np
import pytest

from tests.service.images import png, tiff
from tests.service.scenes import gltf_document, quad

W, H = 64, 48
FX, FY, CX, CY = 50.0, 45.0, 30.5, 25.0
LABEL_A, LABEL_B, LABEL_C = 1, 300, 7


def _label_color(label: int) -> list[float]:
    return [(label & 255) / 255, (label >> 8 & 255) / 255, 0.0, 1.0]


def drake_scene() -> bytes:
    yfov = 2 * math.atan(H / 2 / FY)
    doc, _ = gltf_document(
        [
            (*quad(-2.0, 0.5), _label_color(LABEL_A)),
            (*quad(-5.0, 1.0, x0=1.5), _label_color(LABEL_B)),
            (*quad(-0.3, 0.04, x0=-0.1, y0=0.1), _label_color(LABEL_C)),
        ],
        yfov=yfov,
        aspect=W / H,
        unlit=False,
    )
    doc["cameras"][0]["perspective"].update({"znear": 0.01, "zfar": 10.0})
    for material in doc["materials"]:  # as Drake writes label materials: emissive = the label
        material["emissiveFactor"] = material["pbrMetallicRoughness"]["baseColorFactor"][:3]
    # quad A keeps vertex colours (COLOR_0), which a label image must ignore
    buffer = doc["buffers"][0]
    blob = base64.b64decode(buffer["uri"].split(",", 1)[1])
    colors = np.tile(np.float32([0.2, 0.9, 0.4, 1.0]), (4, 1)).tobytes()
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(colors)})
    doc["accessors"].append(
        {
            "bufferView": len(doc["bufferViews"]) - 1,
            "componentType": 5126,
            "count": 4,
            "type": "VEC4",
        }
    )
    doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = len(doc["accessors"]) - 1
    blob += colors
    buffer["byteLength"] = len(blob)
    buffer["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    return json.dumps(doc, indent=1).encode()


def drake_form(scene: bytes, image_type: str, **depth: float) -> tuple[bytes, str]:
    """The multipart body as Drake's client (libcurl) builds it, and its Content-Type."""
    fields = {
        "center_x": f"{CX:.6f}",
        "center_y": f"{CY:.6f}",
        "far": f"{10.0:.6f}",
        "focal_x": f"{FX:.6f}",
        "focal_y": f"{FY:.6f}",
        "fov_x": f"{2 * math.atan(W / 2 / FX):.6f}",
        "fov_y": f"{2 * math.atan(H / 2 / FY):.6f}",
        "height": str(H),
        "image_type": image_type,
        **{k: f"{v:.6f}" for k, v in depth.items()},
        "near": f"{0.01:.6f}",
        "scene_sha256": hashlib.sha256(scene).hexdigest(),
        "submit": "Render",
        "width": str(W),
    }
    boundary = "------------------------" + uuid.uuid4().hex[:16]
    parts = []
    for name in sorted(fields):
        parts.append(
            f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'
            f"{fields[name]}\r\n".encode()
        )
    parts.append(
        f'--{boundary}\r\nContent-Disposition: form-data; name="scene"; '
        f'filename="0000000000000000002-{image_type}.gltf"\r\n'
        f"Content-Type: model/gltf+json\r\n\r\n".encode()
        + scene
        + b"\r\n"
    )
    parts.append(f"--{boundary}--\r\n".encode())
    return b"".join(parts), f"multipart/form-data; boundary={boundary}"


@pytest.fixture
def needs_gltf():
    pytest.importorskip("renderer.scene.gltf")


def _post(client, image_type: str, **depth: float):
    body, content_type = drake_form(drake_scene(), image_type, **depth)
    return client.post(
        "/render", content=body, headers={"content-type": content_type, "expect": ""}
    )


def test_depth_is_float32_tiff_metres_with_sentinels(client, needs_gltf):
    r = _post(client, "depth", min_depth=0.5, max_depth=4.0)
    assert r.status_code == 200, r.text
    depth = tiff(r.content)
    assert depth.dtype == np.float32 and depth.shape == (H, W)
    np.testing.assert_allclose(depth[18:33, 22:35], 2.0, rtol=1e-5)  # quad A, z along the axis
    assert depth[9, 13] == 0.0  # quad C at 0.3 m < min_depth: too close
    assert np.isinf(depth[25, 50])  # quad B at 5 m > max_depth: too far
    assert np.isinf(depth[45, 2])  # nothing hit
    # A's edges follow the off-centre intrinsics: u = 50·(±0.5)/2 + 30.5 ∈ [18, 43]
    assert (depth[24, 19:42] == np.float32(2.0)).all()
    assert not (depth[24, [16, 45]] == np.float32(2.0)).any()


def test_label_is_exact_colours_on_white(client, needs_gltf):
    r = _post(client, "label")
    assert r.status_code == 200, r.text
    rgb = png(r.content)[..., :3].astype(np.int64)
    assert rgb.shape == (H, W, 3)
    labels = rgb[..., 0] | rgb[..., 1] << 8
    white = (rgb == 255).all(-1)
    assert (labels[18:33, 22:35] == LABEL_A).all()
    assert labels[25, 50] == LABEL_B
    assert labels[9, 13] == LABEL_C
    assert white[45, 2] and white[0, 63]
    # every pixel is white or exactly one of the labels: no blending, lighting or sRGB
    assert set(np.unique(labels[~white]).tolist()) == {LABEL_A, LABEL_B, LABEL_C}


def test_color_is_rgba_png(client, needs_gltf):
    r = _post(client, "color")
    assert r.status_code == 200, r.text
    rgba = png(r.content)
    assert rgba.shape == (H, W, 4) and rgba.dtype == np.uint8
    assert rgba[24, 30, 3] == 255 and rgba[45, 2, 3] == 0


def test_errors_are_short_plain_text(client):
    scene = drake_scene()
    body, content_type = drake_form(scene, "depth")  # no min_depth/max_depth
    r = client.post("/render", content=body, headers={"content-type": content_type})
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("text/plain")
    assert len(r.content) < 8192 and "min_depth" in r.text
    tampered = body.replace(hashlib.sha256(scene).hexdigest().encode(), b"0" * 64)
    r = client.post("/render", content=tampered, headers={"content-type": content_type})
    assert r.status_code == 400 and "scene_sha256" in r.text
    for field, value in (("focal_x", "inf"), ("width", "0"), ("height", "\uff11\uff12")):
        body, content_type = drake_form(scene, "color")
        body = re.sub(
            rb'(name="%s"\r\n\r\n)[^\r]*' % field.encode(), rb"\g<1>" + value.encode(), body
        )
        r = client.post("/render", content=body, headers={"content-type": content_type})
        assert r.status_code == 422 and field in r.text, (field, r.text)
    body, content_type = drake_form(scene, "normals")
    r = client.post("/render", content=body, headers={"content-type": content_type})
    assert r.status_code == 422 and "image_type" in r.text
    r = client.post("/render", json={"scene": 1})
    assert r.status_code == 415 and r.headers["content-type"].startswith("text/plain")
