"""The benchmark scenes, written as glTF 2.0 binaries (the llvmpipe peer reads the same files).

- ``sphere_100k`` / ``sphere_1m``: UV spheres of 100,000 and 1,000,000 triangles, indexed
  quad by quad, grey, a directional and a point light, camera at (0, 0.8, 3.2);
- ``textured_plane``: a 200 × 200 ground plane (32 × 32 quads) with a 1024² checkerboard
  repeated 32 times, seen at a grazing angle by a 16:9 camera;
- ``small_scene``: a textured cube (clamp to edge) and a 352-triangle sphere under a scaled
  parent node; 364 triangles.

Materials carry ``extras.phong`` = {ks: 0.5, shininess: 32}, the peer's defaults, so both
renderers evaluate the same Phong model.

usage: python bench/scenes.py [OUT_DIR]  (from any directory; default: bench/scenes beside it)
"""

from __future__ import annotations

import argparse
import io
import math
from pathlib import Path

import numpy as np
import pygltflib as gl
from PIL import Image

PHONG = {"phong": {"ks": [0.5, 0.5, 0.5], "shininess": 32.0}}


def uv_sphere(slices: int, stacks: int, radius: float = 1.0) -> tuple[np.ndarray, ...]:
    """Positions, normals, uvs and (T, 3) uint32 indices; one triangle per pole quad, so
    2·slices·(stacks − 1) triangles, emitted quad by quad."""
    theta = np.linspace(0.0, math.pi, stacks + 1)
    phi = np.linspace(0.0, 2 * math.pi, slices + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    n = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1).reshape(-1, 3)
    uv = np.stack([p / (2 * math.pi), t / math.pi], -1).reshape(-1, 2)
    i, j = np.meshgrid(np.arange(stacks), np.arange(slices), indexing="ij")
    a = i * (slices + 1) + j
    b, c, d = a + slices + 1, a + slices + 2, a + 1
    tri = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], 2)
    keep = np.ones((stacks, slices, 2), bool)
    keep[-1, :, 0] = False
    keep[0, :, 1] = False
    return (
        (n * radius).astype(np.float32),
        n.astype(np.float32),
        uv.astype(np.float32),
        tri[keep].astype(np.uint32),
    )


def grid_plane(size: float, cells: int, tiles: float) -> tuple[np.ndarray, ...]:
    s = np.linspace(-size / 2, size / 2, cells + 1)
    x, z = np.meshgrid(s, s, indexing="xy")
    pos = np.stack([x, np.zeros_like(x), z], -1).reshape(-1, 3).astype(np.float32)
    nrm = np.tile(np.float32([0, 1, 0]), (pos.shape[0], 1))
    t = np.linspace(0, tiles, cells + 1)
    u, v = np.meshgrid(t, t, indexing="xy")
    uv = np.stack([u, v], -1).reshape(-1, 2).astype(np.float32)
    i, j = np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij")
    a = i * (cells + 1) + j
    b, c, d = a + 1, a + cells + 2, a + cells + 1
    idx = np.stack([np.stack([a, d, c], -1), np.stack([a, c, b], -1)], 2)
    return pos, nrm, uv, idx.reshape(-1, 3).astype(np.uint32)


def cube(half: float) -> tuple[np.ndarray, ...]:
    faces = [
        ((1, 0, 0), (0, 0, -1), (0, -1, 0)),
        ((-1, 0, 0), (0, 0, 1), (0, -1, 0)),
        ((0, 1, 0), (1, 0, 0), (0, 0, 1)),
        ((0, -1, 0), (1, 0, 0), (0, 0, -1)),
        ((0, 0, 1), (1, 0, 0), (0, -1, 0)),
        ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
    ]
    pos, nrm, uv, idx = [], [], [], []
    for f, (n, u, v) in enumerate(faces):
        n, u, v = map(np.array, (n, u, v))
        for s, t in ((0, 0), (1, 0), (1, 1), (0, 1)):
            pos.append((n + (2 * s - 1) * u + (2 * t - 1) * v) * half)
            nrm.append(n)
            uv.append((s, t))
        k = 4 * f
        ccw = np.dot(np.cross(u, v), n) > 0
        idx += (
            [(k, k + 1, k + 2), (k, k + 2, k + 3)]
            if ccw
            else [(k, k + 2, k + 1), (k, k + 3, k + 2)]
        )
    return (
        np.array(pos, np.float32),
        np.array(nrm, np.float32),
        np.array(uv, np.float32),
        np.array(idx, np.uint32),
    )


def png(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def checker(size: int = 1024, check: int = 64) -> bytes:
    y, x = np.mgrid[0:size, 0:size]
    img = (((x // check) + (y // check)) % 2 * 255).astype(np.uint8)
    return png(np.stack([img] * 3, -1))


def marker(size: int = 256) -> bytes:
    y, x = np.mgrid[0:size, 0:size]
    img = np.zeros((size, size, 3), np.uint8)
    img[..., 0] = x * 255 // (size - 1)
    img[..., 1] = y * 255 // (size - 1)
    q = size // 8
    img[q : 3 * q, q : 3 * q] = (0, 0, 255)
    return png(img)


def look_at_quat(eye, target, up=(0.0, 1.0, 0.0)) -> list[float]:
    f = np.subtract(target, eye, dtype=float)
    f /= np.linalg.norm(f)
    if abs(np.dot(f, up)) > 0.99:
        up = (0.0, 0.0, 1.0)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    m = np.stack([r, np.cross(r, f), -f], 1)
    w = math.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    if w > 1e-6:
        return [
            (m[2, 1] - m[1, 2]) / (4 * w),
            (m[0, 2] - m[2, 0]) / (4 * w),
            (m[1, 0] - m[0, 1]) / (4 * w),
            w,
        ]
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
    q = [0.0] * 4
    q[i], q[j], q[k], q[3] = (
        s / 4,
        (m[j, i] + m[i, j]) / s,
        (m[k, i] + m[i, k]) / s,
        (m[k, j] - m[j, k]) / s,
    )
    return q


class Builder:
    """A minimal GLB writer on pygltflib: one buffer, one view per accessor."""

    def __init__(self) -> None:
        self.g = gl.GLTF2(asset=gl.Asset(version="2.0"), scene=0)
        self.blob = bytearray()
        self.lights: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        self.g.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(data), target=target)
        )
        self.blob += data
        return len(self.g.bufferViews) - 1

    def accessor(self, arr: np.ndarray, kind: str, target: int | None) -> int:
        ctype = gl.UNSIGNED_INT if arr.dtype == np.uint32 else gl.FLOAT
        view = self.view(np.ascontiguousarray(arr).tobytes(), target)
        acc = gl.Accessor(bufferView=view, componentType=ctype, count=int(arr.shape[0]), type=kind)
        if kind == "VEC3" and ctype == gl.FLOAT:
            acc.min, acc.max = arr.min(0).tolist(), arr.max(0).tolist()
        self.g.accessors.append(acc)
        return len(self.g.accessors) - 1

    def texture(self, data: bytes, wrap: int) -> int:
        self.g.images.append(gl.Image(bufferView=self.view(data), mimeType="image/png"))
        self.g.samplers.append(gl.Sampler(magFilter=9729, minFilter=9987, wrapS=wrap, wrapT=wrap))
        self.g.textures.append(
            gl.Texture(source=len(self.g.images) - 1, sampler=len(self.g.samplers) - 1)
        )
        return len(self.g.textures) - 1

    def material(
        self, name: str, color, texture: int | None = None, emissive=(0.0, 0.0, 0.0)
    ) -> int:
        pbr = gl.PbrMetallicRoughness(
            baseColorFactor=list(color), metallicFactor=0.0, roughnessFactor=1.0
        )
        if texture is not None:
            pbr.baseColorTexture = gl.TextureInfo(index=texture)
        self.g.materials.append(
            gl.Material(
                name=name, pbrMetallicRoughness=pbr, emissiveFactor=list(emissive), extras=PHONG
            )
        )
        return len(self.g.materials) - 1

    def mesh(self, pos, nrm, uv, idx, material: int) -> int:
        attrs = gl.Attributes(
            POSITION=self.accessor(pos, "VEC3", gl.ARRAY_BUFFER),
            NORMAL=self.accessor(nrm, "VEC3", gl.ARRAY_BUFFER),
            TEXCOORD_0=self.accessor(uv, "VEC2", gl.ARRAY_BUFFER),
        )
        prim = gl.Primitive(
            attributes=attrs,
            material=material,
            indices=self.accessor(idx.reshape(-1), "SCALAR", gl.ELEMENT_ARRAY_BUFFER),
        )
        self.g.meshes.append(gl.Mesh(primitives=[prim]))
        return len(self.g.meshes) - 1

    def node(self, **kw) -> int:
        self.g.nodes.append(gl.Node(**kw))
        return len(self.g.nodes) - 1

    def camera(self, eye, target, yfov_deg, aspect, znear, zfar) -> int:
        self.g.cameras.append(
            gl.Camera(
                type="perspective",
                perspective=gl.Perspective(
                    yfov=math.radians(yfov_deg), aspectRatio=aspect, znear=znear, zfar=zfar
                ),
            )
        )
        return self.node(
            camera=len(self.g.cameras) - 1,
            translation=[float(v) for v in eye],
            rotation=look_at_quat(eye, target),
        )

    def light(self, kind: str, color, intensity: float, position=None, direction=None) -> int:
        self.lights.append({"type": kind, "color": list(color), "intensity": intensity})
        kw: dict = {"extensions": {"KHR_lights_punctual": {"light": len(self.lights) - 1}}}
        if position is not None:
            kw["translation"] = list(position)
        if direction is not None:
            kw["rotation"] = look_at_quat((0, 0, 0), direction)
        return self.node(**kw)

    def save(self, path: Path, roots: list[int]) -> None:
        self.g.scenes = [gl.Scene(nodes=roots)]
        self.g.buffers = [gl.Buffer(byteLength=len(self.blob))]
        if self.lights:
            self.g.extensionsUsed = ["KHR_lights_punctual"]
            self.g.extensions = {"KHR_lights_punctual": {"lights": self.lights}}
        self.g.set_binary_blob(bytes(self.blob))
        self.g.save_binary(str(path))


def sphere_scene(path: Path, slices: int, stacks: int) -> None:
    b = Builder()
    mesh = b.mesh(*uv_sphere(slices, stacks), b.material("grey", (0.7, 0.7, 0.7, 1.0)))
    b.save(
        path,
        [
            b.node(mesh=mesh),
            b.camera((0.0, 0.8, 3.2), (0, 0, 0), 45.0, 1.0, 0.1, 100.0),
            b.light("directional", (1, 1, 1), 0.8, direction=(-0.5, -0.6, -0.6)),
            b.light("point", (1.0, 0.85, 0.6), 0.4, position=(3.0, 2.0, 2.0)),
        ],
    )


def plane_scene(path: Path) -> None:
    b = Builder()
    material = b.material("checker", (1, 1, 1, 1), texture=b.texture(checker(), 10497))
    mesh = b.mesh(*grid_plane(200.0, 32, 32.0), material)
    b.save(
        path,
        [
            b.node(mesh=mesh),
            b.camera((0.0, 1.5, 95.0), (0.0, 0.0, 75.0), 40.0, 16 / 9, 0.1, 300.0),
            b.light("directional", (1, 1, 1), 0.9, direction=(0.2, -1.0, -0.3)),
        ],
    )


def small_scene(path: Path) -> None:
    b = Builder()
    m_cube = b.material("cube", (1, 1, 1, 1), texture=b.texture(marker(), 33071))
    m_sph = b.material("red", (0.8, 0.15, 0.1, 1.0), emissive=(0.05, 0.0, 0.0))
    axis = np.array([0.3, 1.0, 0.1]) / np.linalg.norm([0.3, 1.0, 0.1])
    half = math.radians(35.0) / 2
    rot = [*(axis * math.sin(half)).tolist(), math.cos(half)]
    n_cube = b.node(mesh=b.mesh(*cube(0.5), m_cube), translation=[-0.7, 0.0, 0.0], rotation=rot)
    n_sph = b.node(
        mesh=b.mesh(*uv_sphere(16, 12, 0.5), m_sph),
        translation=[0.8, 0.1, 0.0],
        scale=[0.9, 0.9, 0.9],
    )
    group = b.node(
        children=[n_cube, n_sph], matrix=[1.2, 0, 0, 0, 0, 1.2, 0, 0, 0, 0, 1.2, 0, 0, -0.1, 0, 1]
    )
    b.save(
        path,
        [
            group,
            b.camera((0.0, 1.2, 4.2), (0, 0, 0), 45.0, 1.0, 0.1, 50.0),
            b.light("directional", (1, 1, 1), 0.7, direction=(-0.4, -0.7, -0.6)),
            b.light("point", (0.6, 0.7, 1.0), 0.5, position=(-2.0, 1.5, 1.5)),
        ],
    )


SCENES = {
    "sphere_100k": lambda p: sphere_scene(p, 250, 201),
    "sphere_1m": lambda p: sphere_scene(p, 1000, 501),
    "textured_plane": plane_scene,
    "small_scene": small_scene,
}


def write_scenes(out: Path) -> dict[str, Path]:
    """Writes every scene that is missing; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, make in SCENES.items():
        path = out / f"{name}.glb"
        if not path.exists():
            make(path)
        paths[name] = path
    return paths


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="Writes the benchmark .glb scenes.")
    parser.add_argument(
        "out",
        nargs="?",
        type=Path,
        default=Path(__file__).resolve().parent / "scenes",
        help="the folder to write them into (default: bench/scenes beside this file)",
    )
    for name, path in write_scenes(parser.parse_args().out).items():
        print(name, path)
