"""Writes docs/lecture.md and its pictures (docs/lecture/*.png): the classic pipeline, topic by
topic in the lecture's order, each with the request that shows it and the contact sheet the
renderer makes from that very request (``make lecture``).

The topics are data (:data:`TOPICS`: one :class:`Topic` each, its request the JSON body of
``POST /v1/compare``), so a new feature is one more entry. ``python docs/make_lecture.py``
renders every picture and writes the page; ``--request SLUG`` prints one topic's request
(the page's own examples use it); ``--markdown`` prints the page without rendering.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from renderer.scene.model import SOLID_TEXTURES  # noqa: E402

DOC = ROOT / "docs" / "lecture.md"
PICTURES = ROOT / "docs" / "lecture"
CELL = 256
"""Width and height of every cell (pixels)."""


@dataclass(frozen=True)
class Topic:
    """One topic of the lecture: a section of the page and one picture.

    Attributes:
        slug: the picture's name (``docs/lecture/<slug>.png``) and ``--request`` key.
        part: the lecture's part it belongs to (the page's ``##`` headings, in order).
        title: the section's heading.
        text: what the picture shows (Markdown paragraphs).
        request: the body of ``POST /v1/compare``: ``scene``, ``settings`` and
            ``variants`` or ``preset`` (and ``columns``).
    """

    slug: str
    part: str
    title: str
    text: str
    request: dict[str, Any]


# ---- small deterministic inputs (textures as base64 PNG, meshes built here) -------------


def _png_base64(pixels: np.ndarray) -> str:
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG", optimize=True)
    return base64.b64encode(buffer.getvalue()).decode()


def checker(size: int = 16, cells: int = 2) -> str:
    """A ``size``² black-and-white checkerboard of ``cells``² squares, base64 PNG."""
    index = np.arange(size) * cells // size
    board = (index[:, None] + index[None, :]) % 2
    return _png_base64(np.where(board[..., None] == 1, 230, 25).astype(np.uint8).repeat(3, -1))


def stripes_height(size: int = 32, period: int = 8) -> str:
    """A grey height map of horizontal ridges (a bump map), base64 PNG."""
    v = 0.5 + 0.5 * np.cos(2 * np.pi * np.arange(size) / period)
    grey = np.rint(255 * np.repeat(v[:, None], size, 1)).astype(np.uint8)
    return _png_base64(grey)


def sky(width: int = 32, height: int = 16) -> str:
    """An equirectangular environment: blue sky, a bright band of sun, dark checkered ground."""
    rows = np.arange(height)[:, None] / (height - 1)
    cols = np.arange(width)[None, :]
    img = np.zeros((height, width, 3), np.float64)
    upper = rows < 0.5
    img[..., 0] = np.where(upper, 0.35 + 0.4 * rows, 0.2)
    img[..., 1] = np.where(upper, 0.55 + 0.3 * rows, 0.2)
    img[..., 2] = np.where(upper, 0.95, 0.2)
    ground = ~upper & (((cols // 4) + (np.arange(height)[:, None] // 2)) % 2 == 0)
    img[ground] = 0.55
    img[3:5, 10:14] = 1.0  # the sun
    return _png_base64(np.rint(255 * img).astype(np.uint8))


def cutout(size: int = 16) -> str:
    """RGBA: white with round holes of alpha 0 (an alpha map for masking), base64 PNG."""
    c = (np.arange(size) + 0.5) % 8 - 4
    hole = (c[:, None] ** 2 + c[None, :] ** 2) < 9
    rgba = np.full((size, size, 4), 255, np.uint8)
    rgba[hole, 3] = 0
    return _png_base64(rgba)


def _r(values: Any) -> Any:
    """Coordinates rounded to 4 decimals (short, exact JSON)."""
    return np.round(np.asarray(values, np.float64), 4).tolist()


def fan(n: int = 12, radius: float = 1.0) -> dict[str, Any]:
    """``n`` triangles around a shared centre vertex in the z = 0 plane."""
    angles = 2 * np.pi * np.arange(n) / n
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles), 0 * angles], 1)
    positions = [[0.0, 0.0, 0.0], *_r(ring)]
    indices = [[0, 1 + i, 1 + (i + 1) % n] for i in range(n)]
    return {"type": "mesh", "positions": positions, "indices": indices, "material": 0}


def starburst(n: int = 40) -> dict[str, Any]:
    """``n`` thin spikes from the centre: edges at every slope, the aliasing test card."""
    positions, indices = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        d = 0.012
        positions += [
            [0.05 * math.cos(a), 0.05 * math.sin(a), 0.0],
            [math.cos(a - d), math.sin(a - d), 0.0],
            [math.cos(a + d), math.sin(a + d), 0.0],
        ]
        indices.append([3 * i, 3 * i + 1, 3 * i + 2])
    return {"type": "mesh", "positions": _r(positions), "indices": indices, "material": 0}


def quad(corners: list[list[float]], material: int, uvs: list | None = None) -> dict[str, Any]:
    """Two triangles over four corners given counter-clockwise."""
    mesh = {"type": "mesh", "positions": corners, "indices": [[0, 1, 2], [0, 2, 3]]}
    if uvs is not None:
        mesh["uvs"] = uvs
    mesh["material"] = material
    return mesh


def t_junction(gap: float = 0.04) -> list[dict[str, Any]]:
    """A big square on the left, two half-height squares on the right sharing its edge; the
    vertex the right squares add on that edge (the T's foot) sits ``gap`` off it, as after a
    subdivision that moved its new vertex: the triangle between is covered by nobody."""
    left = quad([[-1, -1, 0], [0, -1, 0], [0, 1, 0], [-1, 1, 0]], 0)
    right = {
        "type": "mesh",
        "positions": [[0, -1, 0], [1, -1, 0], [1, 0, 0], [gap, 0, 0], [1, 1, 0], [0, 1, 0]],
        "indices": [[0, 1, 2], [0, 2, 3], [3, 2, 4], [3, 4, 5]],
        "material": 0,
    }
    return [left, right]


def cyclic_bars() -> list[dict[str, Any]]:
    """Three bars, each above the next at one end and below the one before at the other:
    no order of whole bars draws them right (the painter's cyclic overlap)."""
    meshes = []
    corners = [
        [math.cos(a), math.sin(a)] for a in (math.pi / 2 + k * 2 * math.pi / 3 for k in range(3))
    ]
    for k in range(3):
        p, q = np.array(corners[k]), np.array(corners[(k + 1) % 3])
        d = (q - p) / np.linalg.norm(q - p)
        n = np.array([-d[1], d[0]]) * 0.16
        a, b = p - 0.35 * d, q + 0.35 * d
        positions = [[*(a - n), 0.3], [*(b - n), -0.3], [*(b + n), -0.3], [*(a + n), 0.3]]
        meshes.append(quad(_r(positions), k))
    return meshes


def ground(uv_repeat: float, size: float = 8.0) -> dict[str, Any]:
    """A square floor (y = 0) with uvs repeating ``uv_repeat`` times across it."""
    h = size / 2
    return quad(
        [[-h, 0, h], [h, 0, h], [h, 0, -h], [-h, 0, -h]],
        0,
        uvs=[[0, uv_repeat], [uv_repeat, uv_repeat], [uv_repeat, 0], [0, 0]],
    )


def _cells(**extra: Any) -> dict[str, Any]:
    return {"width": CELL, "height": CELL, **extra}


# ---- the topics, in the lecture's order -----------------------------------------------------

SCAN = "Scan conversion"
SHADING = "Shading"
TEXTURE = "Texture mapping"
VISIBILITY = "Visible-surface determination"
PARTS = (SCAN, SHADING, TEXTURE, VISIBILITY)

LOW_POLY_SPHERE = {"type": "sphere", "radius": 1, "segments": 14, "rings": 7, "material": 0}
KEY_LIGHT = {"type": "point", "position": [2, 2.5, 3], "intensity": 14}

TOPICS: list[Topic] = [
    Topic(
        "scan-conversion",
        SCAN,
        "Which pixels a triangle fills: edge functions and the top-left rule",
        "Scan conversion decides which pixels each triangle covers. The rasterizer evaluates "
        "the three edge functions of a triangle at every pixel centre in exact integer "
        "arithmetic (8 bits below the pixel) and fills the pixels inside all three. A centre "
        "lying exactly on an edge shared by two triangles belongs to only one of them: the one "
        "for which that edge is a *top* or a *left* edge. Here twelve half-transparent "
        "triangles meet at the centre: a pixel drawn twice would be darker, a pixel missed "
        "would show the white background, and neither happens, however the edges fall. The "
        "wireframe beside it shows the triangles.",
        {
            "scene": {
                "meshes": [fan()],
                "materials": [
                    {"color": [0.1, 0.3, 0.9, 0.5], "unlit": True, "alpha_mode": "blend"}
                ],
                "camera": {"eye": [0, 0, 2.7], "target": [0, 0, 0]},
            },
            "settings": _cells(background=[1, 1, 1, 1], shading="unlit"),
            "variants": [{}, {"shading": "wireframe"}],
        },
    ),
    Topic(
        "aliasing",
        SCAN,
        "Aliasing and supersampling",
        "A pixel is either in or out, so a slanted edge becomes a staircase and thin spikes "
        "break into dotted runs (aliasing: detail finer than the pixel grid masquerades as "
        "coarser patterns). `samples: n` rasterizes √n × √n sample positions per pixel and "
        "averages them (a box filter), so each edge pixel gets the fraction of it covered.",
        {
            "scene": {
                "meshes": [starburst()],
                "materials": [{"color": [1, 1, 1], "unlit": True}],
                "camera": {"eye": [0, 0, 2.5], "target": [0, 0, 0]},
            },
            "settings": _cells(background=[0, 0, 0, 1]),
            "variants": [{"samples": 1}, {"samples": 4}, {"samples": 16}],
            "columns": 3,
        },
    ),
    Topic(
        "sweep-line",
        SCAN,
        "The other way to scan-convert: a sweep line over an active edge table",
        "The classic scan-line converter walks the rows top to bottom with an *active edge "
        "table*: the edges a row crosses, sorted by the row they enter at, each stepped from row "
        "to row by an exact integer quotient and remainder (no division per row), the span "
        'between a triangle\'s left and right edge filled. `rasterizer: "sweep_line"` does '
        "that; under the same top-left rule it covers exactly the pixels of the edge functions "
        "(the two cells are the same bytes; the tests compare them triangle by triangle).",
        {
            "scene": {
                "meshes": [fan()],
                "materials": [
                    {"color": [0.1, 0.3, 0.9, 0.5], "unlit": True, "alpha_mode": "blend"}
                ],
                "camera": {"eye": [0, 0, 2.7], "target": [0, 0, 0]},
            },
            "settings": _cells(background=[1, 1, 1, 1], shading="unlit"),
            "variants": [{"rasterizer": "edge_function"}, {"rasterizer": "sweep_line"}],
        },
    ),
    Topic(
        "shading-modes",
        SHADING,
        "Flat, Gouraud and Phong shading",
        "The illumination formula I = I_E + K_A I_AL + Σ_i (K_D (N·L_i) + K_S (V·R_i)^n) S_i "
        "I_i can be evaluated once per polygon (`flat`: the face normal at the centroid, every "
        "pixel the same colour, the mesh looks faceted), once per vertex and interpolated "
        "across the triangle (`gouraud`: smooth, but highlights smear and can vanish), or once "
        "per pixel with the interpolated, renormalized normal (`phong` shading, not to be "
        "confused with the Phong reflectance model it evaluates). `wireframe`, `unlit` and "
        "`normals` (N/2 + 1/2 as a colour) show the mesh, the material and the normals; `toon` "
        "and `hatching` are the non-photorealistic modes (N·L through a ramp of bands, and tonal "
        "art maps chosen by intensity). The "
        "sphere has 14 × 7 segments.",
        {
            "scene": {
                "meshes": [LOW_POLY_SPHERE],
                "materials": [{"color": [0.8, 0.15, 0.1], "roughness": 0.35}],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 3.2], "target": [0, 0, 0]},
            },
            "settings": _cells(),
            "preset": "shading",
        },
    ),
    Topic(
        "mach-bands",
        SHADING,
        "Mach bands",
        "The eye exaggerates the step between two adjacent shades: each flat facet of this "
        "cylinder seems lighter along its edge with the darker neighbour and darker along its "
        "edge with the lighter one (Mach bands), though every facet is a single colour. "
        "Gouraud shading removes the steps but keeps the kinks: intensity interpolated "
        "piecewise-linearly changes slope at every edge, and the eye sees bands there too.",
        {
            "scene": {
                "meshes": [
                    {"type": "cylinder", "radius": 1, "height": 2.2, "segments": 12, "material": 0}
                ],
                "materials": [{"kd": [0.8, 0.8, 0.8], "ks": [0, 0, 0], "shininess": 1}],
                "lights": [{"type": "directional", "direction": [-1, 0, -0.35], "intensity": 1}],
                "camera": {"eye": [0, 0, 4], "target": [0, 0, 0]},
            },
            "settings": _cells(ambient=[0.05, 0.05, 0.05]),
            "variants": [{"shading": "flat"}, {"shading": "gouraud"}],
        },
    ),
    Topic(
        "highlights",
        SHADING,
        "Highlights lost by Gouraud shading",
        "A point light just above the middle of a floor makes a small highlight. Gouraud "
        "shading lights only the vertices: on the left floor (2 triangles) no vertex is near "
        "the highlight, so it is gone; on the right floor (32 × 32 squares) the vertices sample "
        "it, coarsely. Phong shading lights every pixel and finds it on both: a fine mesh, or "
        "per-pixel lighting.",
        {
            "scene": {
                "meshes": [
                    {
                        "type": "plane",
                        "size": 1.8,
                        "subdivisions": 1,
                        "translation": [-1, 0, 0],
                        "material": 0,
                    },
                    {
                        "type": "plane",
                        "size": 1.8,
                        "subdivisions": 32,
                        "translation": [1, 0, 0],
                        "material": 0,
                    },
                ],
                "materials": [{"kd": [0.2, 0.2, 0.45], "ks": [0.8, 0.8, 0.8], "shininess": 150}],
                "lights": [
                    {"type": "point", "position": [-1, 0.6, 0.2], "intensity": 0.3},
                    {"type": "point", "position": [1, 0.6, 0.2], "intensity": 0.3},
                ],
                "camera": {"eye": [0, 2.4, 2.0], "target": [0, 0, 0]},
            },
            "settings": _cells(headlight=False),
            "variants": [{"shading": "gouraud"}, {"shading": "phong"}],
        },
    ),
    Topic(
        "silhouettes",
        SHADING,
        "Polygonal silhouettes",
        "Interpolated normals make the inside of a coarse mesh look round, but not its outline: "
        "the silhouette is still the polygon's. The left sphere has 10 × 5 segments, the right "
        "64 × 32; Gouraud and Phong shading smooth both interiors, only more triangles smooth "
        "the outline.",
        {
            "scene": {
                "meshes": [
                    {
                        "type": "sphere",
                        "radius": 0.8,
                        "segments": 10,
                        "rings": 5,
                        "translation": [-0.95, 0, 0],
                        "material": 0,
                    },
                    {
                        "type": "sphere",
                        "radius": 0.8,
                        "segments": 64,
                        "rings": 32,
                        "translation": [0.95, 0, 0],
                        "material": 0,
                    },
                ],
                "materials": [{"color": [0.2, 0.5, 0.2], "roughness": 0.4}],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 5.6], "target": [0, 0, 0]},
            },
            "settings": _cells(samples=4),
            "variants": [{"shading": "gouraud"}, {"shading": "phong"}],
        },
    ),
    Topic(
        "perspective-distortion",
        SHADING,
        "Perspective distortion of screen-space interpolation",
        "Interpolating an attribute linearly in screen space is wrong under perspective: a "
        "quantity linear across the 3D triangle is linear in screen space only after dividing "
        "by w. Perspective-correct interpolation interpolates s/w, t/w and 1/w and divides at "
        "each pixel; `interpolation: affine` interpolates s and t directly, and the checker on "
        "this floor, two triangles seen at an angle, bends along their shared diagonal. The "
        "same distortion afflicts Gouraud colours and every other interpolated attribute.",
        {
            "scene": {
                "meshes": [ground(4, size=4)],
                "materials": [
                    {
                        "color": [1, 1, 1],
                        "unlit": True,
                        "textures": {"base_color": {"image": checker(16, 2)}},
                    }
                ],
                "camera": {"eye": [0, 1.1, 3.1], "target": [0, 0, -0.3]},
            },
            "settings": _cells(texture_filter="nearest"),
            "preset": "interpolation",
        },
    ),
    Topic(
        "t-junctions",
        SHADING,
        "T-junctions",
        "Where a vertex of one polygon lies on the edge of another (a T-junction), the two "
        "sides no longer share that edge. Here the two right squares add a vertex in the "
        "middle of the big square's right edge, and it sits 0.04 units off it, as after a "
        "subdivision that moved it: the sliver between them is covered by nobody and the "
        "yellow background shows through the crack. The shading breaks too: a light just in "
        "front of the T's foot brightens that vertex, but the big square's edge interpolates "
        "only its two dark corners, so under Gouraud shading the two sides of the edge differ; "
        "Phong shading, lit per pixel, matches across it (the crack stays).",
        {
            "scene": {
                "meshes": t_junction(),
                "materials": [{"kd": [0.7, 0.7, 0.7], "ks": [0, 0, 0], "shininess": 1}],
                "lights": [{"type": "point", "position": [0.05, 0, 0.35], "intensity": 0.12}],
                "camera": {"eye": [0, 0, 2.6], "target": [0, 0, 0]},
            },
            "settings": _cells(
                headlight=False, ambient=[0.05, 0.05, 0.05], background=[1, 0.85, 0, 1]
            ),
            "variants": [{"shading": "gouraud"}, {"shading": "phong"}, {"shading": "wireframe"}],
            "columns": 3,
        },
    ),
    Topic(
        "texture-filters",
        TEXTURE,
        "Texture filtering: nearest, bilinear, mipmaps, summed-area tables, anisotropic",
        "Each pixel must sample the texture over its footprint. Near the camera a texel covers "
        "many pixels (magnification); towards the horizon a pixel covers many texels "
        "(minification) and point sampling aliases into moiré. `nearest` takes one texel, "
        "`bilinear` blends four; `trilinear` blends two levels of a mip pyramid (prefiltered "
        "at every power of two, level λ = log2 of the footprint), blurry where the footprint "
        "is long and thin; `summed_area` averages the footprint's bounding box from four "
        "lookups in Crow's summed-area table, better along one axis; `anisotropic` takes up to "
        "16 trilinear taps along the footprint's long axis, closest to the ideal elliptical "
        "filter.",
        {
            "scene": {
                "meshes": [ground(40, size=16)],
                "materials": [
                    {
                        "color": [1, 1, 1],
                        "unlit": True,
                        "textures": {"base_color": {"image": checker(16, 2)}},
                    }
                ],
                "camera": {"eye": [0, 0.6, 8], "target": [0, 0, -2], "yfov_deg": 50},
            },
            "settings": _cells(),
            "preset": "texture_filter",
        },
    ),
    Topic(
        "modulation-and-illumination-maps",
        TEXTURE,
        "Modulation and illumination maps",
        "The simplest use of a texture scales the result of lighting: I = T(s, t) (I_E + K_A "
        "I_A + Σ (K_D (N·L) + K_S (V·R)^n) S_L I_L + …). Here a checkerboard is the base "
        "colour, which the material mapping makes K_D and K_A: the illumination-mapping form "
        "K_D(s, t), lit per pixel (`phong`), while `unlit` shows the texture alone. Every "
        "other term can come from a map in the same way (the `ks`, `shininess`, `emissive`, "
        "`occlusion` and `alpha` texture slots).",
        {
            "scene": {
                "meshes": [{"type": "sphere", "radius": 1, "material": 0}],
                "materials": [
                    {
                        "color": [1, 1, 1],
                        "roughness": 0.3,
                        "textures": {"base_color": {"image": checker(64, 8)}},
                    }
                ],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 3.2], "target": [0, 0, 0]},
            },
            "settings": _cells(),
            "variants": [{"shading": "unlit"}, {"shading": "phong"}],
        },
    ),
    Topic(
        "solid-textures",
        TEXTURE,
        "Solid textures",
        "A solid texture is indexed by the 3D position instead of (s, t): no parameterization, "
        "no seams, and computed on the fly rather than stored. From left to right: "
        + ", ".join(f"`{kind}`" for kind in SOLID_TEXTURES)
        + " (Perlin's improved noise, its turbulence bent into marble veins and wood rings).",
        {
            "scene": {
                "meshes": [
                    {
                        "type": "sphere",
                        "radius": 0.45,
                        "translation": [round(1.05 * (i - (len(SOLID_TEXTURES) - 1) / 2), 4), 0, 0],
                        "material": i,
                    }
                    for i in range(len(SOLID_TEXTURES))
                ],
                "materials": [
                    {
                        "roughness": 0.5,
                        "solid_texture": {
                            "type": kind,
                            "scale": 3,
                            "colors": [[0.15, 0.1, 0.05], [0.9, 0.8, 0.6]],
                        },
                    }
                    for kind in SOLID_TEXTURES
                ],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 2.3], "target": [0, 0, 0], "yfov_deg": 30},
            },
            "settings": {"width": 2 * CELL, "height": CELL // 2},
            "variants": [{"shading": "unlit"}, {"shading": "phong"}],
            "columns": 1,
        },
    ),
    Topic(
        "bump-mapping",
        TEXTURE,
        "Bump and normal mapping",
        "A texture can perturb the normal instead of the colour: a bump map's grey values are "
        "heights, and the gradient of the height tilts the normal, so the smooth sphere "
        "catches the light as if ridged (a normal map stores the perturbed normal itself, in "
        "RGB). The geometry is untouched: the outline stays round, and the `normals` view, "
        "which draws the mesh's own interpolated normals (no maps), is smooth.",
        {
            "scene": {
                "meshes": [{"type": "sphere", "radius": 1, "material": 0}],
                "materials": [
                    {
                        "color": [0.75, 0.6, 0.3],
                        "roughness": 0.4,
                        "textures": {"bump": {"image": stripes_height(64, 4), "scale": 2}},
                    }
                ],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 3.2], "target": [0, 0, 0]},
            },
            "settings": _cells(),
            "variants": [{"shading": "phong"}, {"shading": "normals"}],
        },
    ),
    Topic(
        "environment-mapping",
        TEXTURE,
        "Environment mapping",
        "An environment map is a picture of everything around the scene: each pixel of a "
        "shiny surface looks it up along the reflected view direction R and adds K_S I_S. "
        "Without one (left) the metal sphere reflects only the light's highlight; with a small "
        "equirectangular sky (right, also drawn as the background) it mirrors the sky, the "
        "sun and the checkered ground.",
        {
            "scene": {
                "meshes": [{"type": "sphere", "radius": 1, "material": 0}],
                "materials": [{"color": [0.95, 0.95, 0.95], "metallic": 1, "roughness": 0.25}],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 3.2], "target": [0, 0, 0]},
            },
            "settings": _cells(),
            "variants": [
                {},
                {"environment": {"image": sky()}, "background": "environment"},
            ],
        },
    ),
    Topic(
        "shadows",
        TEXTURE,
        "Shadows (S_i from a shadow map)",
        "The S_i of the formula is the light's visibility. With `shadows: true` each light "
        "first renders the scene's depth from its own point of view (a shadow map); a pixel "
        "whose distance to the light is more than the map's is in shadow. The torus shadows "
        "itself and the floor.",
        {
            "scene": {
                "meshes": [
                    {
                        "type": "torus",
                        "major_radius": 0.8,
                        "minor_radius": 0.25,
                        "rotation": [0.5, 0, 0, 0.866],
                        "translation": [0, 0.6, 0],
                        "material": 0,
                    },
                    {"type": "plane", "size": 5, "translation": [0, -0.3, 0], "material": 1},
                ],
                "materials": [
                    {"color": [0.85, 0.5, 0.1], "roughness": 0.4},
                    {"color": [0.6, 0.6, 0.6]},
                ],
                "lights": [
                    {
                        "type": "spot",
                        "position": [1.5, 4, 1.5],
                        "direction": [-0.35, -1, -0.35],
                        "intensity": 40,
                        "outer_cone_deg": 40,
                    }
                ],
                "camera": {"eye": [0, 2.4, 3.6], "target": [0, 0.1, 0]},
            },
            "settings": _cells(headlight=False),
            "variants": [{"shadows": False}, {"shadows": True}],
        },
    ),
    Topic(
        "alpha",
        TEXTURE,
        "Alpha: masks and blending",
        "A texture can also hold coverage. The square in front has an alpha map with round "
        "holes and `alpha_mode: mask`: fragments below the cutoff are discarded and the sphere "
        "behind shows through; how round the holes are depends on the filter that "
        "interpolates the alpha (`nearest` keeps the texels' squares). Blended materials "
        "(`alpha_mode: blend`, as in the first picture of this page) are composited front to "
        "back over what lies behind.",
        {
            "scene": {
                "meshes": [
                    {"type": "sphere", "radius": 0.7, "translation": [0, 0, -0.8], "material": 1},
                    quad(
                        [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
                        0,
                        uvs=[[0, 2], [2, 2], [2, 0], [0, 0]],
                    ),
                ],
                "materials": [
                    {
                        "color": [0.9, 0.9, 0.9],
                        "alpha_mode": "mask",
                        "double_sided": True,
                        "textures": {"base_color": {"image": cutout(16)}},
                    },
                    {"color": [0.1, 0.4, 0.9], "roughness": 0.3},
                ],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
            },
            "settings": _cells(),
            "variants": [{"texture_filter": "nearest"}, {"texture_filter": "bilinear"}],
        },
    ),
    Topic(
        "non-photorealistic",
        TEXTURE,
        "Non-photorealistic rendering: toon shading, outlines, hatching",
        "Texture stages need not imitate light. `toon` passes N·L through a 1-D ramp of a few "
        "flat bands (3 by default, or an uploaded ramp); `outlines` draws the silhouette and "
        "the creases (normals more than `crease_deg` apart) found in the depth and normal "
        "buffers, `width_px` wide in output pixels; `hatching` picks, by the light's "
        "intensity, between the tones of a tonal art map (strokes, darker tones keeping the "
        "lighter ones' strokes) laid on in the surface's uv.",
        {
            "scene": {
                "meshes": [
                    {
                        "type": "torus",
                        "major_radius": 0.75,
                        "minor_radius": 0.3,
                        "rotation": [0.5, 0, 0, 0.866],
                        "material": 0,
                    }
                ],
                "materials": [{"color": [0.9, 0.55, 0.2], "roughness": 0.4}],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0.4, 3], "target": [0, 0, 0]},
            },
            "settings": _cells(background=[1, 1, 1, 1]),
            "variants": [
                {"shading": "phong"},
                {"shading": "toon"},
                {"shading": "toon", "outlines": {"width_px": 2, "crease_deg": 50}},
                {"shading": "hatching"},
            ],
            "columns": 2,
        },
    ),
    Topic(
        "projective-texturing",
        TEXTURE,
        "Image-based rendering: a photograph projected onto coarse geometry",
        "Projective texture mapping puts a texture where a slide projector would: from a camera "
        "pose, through its lens. `projectors: [{image, camera}]` projects the image onto "
        "whatever the projector sees; surfaces it cannot see (found with a depth map from the "
        "projector, as a shadow map is) keep their own material. Seen from the projector's own "
        "pose the photo comes back exactly; from elsewhere it lies on the box and the floor, "
        "and the box's shadow in the projection shows the floor's own grey.",
        {
            "scene": {
                "meshes": [
                    {"type": "cube", "size": 0.8, "translation": [0, 0.4, 0], "material": 0},
                    {"type": "plane", "size": 4, "material": 0},
                ],
                "materials": [{"color": [0.6, 0.6, 0.6]}],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [2.2, 1.8, 2.6], "target": [0, 0.3, 0]},
            },
            "settings": _cells(),
            "variants": [
                {},
                {
                    "projectors": [
                        {
                            "image": checker(64, 8),
                            "camera": {"eye": [-0.6, 2.2, 1.6], "target": [0, 0.2, 0]},
                        }
                    ]
                },
            ],
        },
    ),
    Topic(
        "transmission",
        TEXTURE,
        "Transmission: the K_T I_T term",
        "The Phong model's transmission term adds what lies behind a surface, K_T I_T, seen "
        "along the refracted ray. A material's `kt` makes it transmissive and its `ior` bends "
        "the ray (Snell's law): the renderer looks up the opaque image behind the surface where "
        "the refracted ray reaches it (the environment where nothing is behind). The left slab "
        "has ior 1 (the checker behind seen straight through), the right one 1.5 (shifted).",
        {
            "scene": {
                "meshes": [
                    quad(
                        [[-2, -1.5, -1], [2, -1.5, -1], [2, 1.5, -1], [-2, 1.5, -1]],
                        1,
                        uvs=[[0, 1.5], [2, 1.5], [2, 0], [0, 0]],
                    ),
                    {
                        "type": "cube",
                        "size": 0.9,
                        "translation": [-0.55, 0, 0],
                        "rotation": [0, 0.259, 0, 0.966],
                        "material": 0,
                    },
                    {
                        "type": "cube",
                        "size": 0.9,
                        "translation": [0.55, 0, 0],
                        "rotation": [0, 0.259, 0, 0.966],
                        "material": 2,
                    },
                ],
                "materials": [
                    {"color": [0.1, 0.12, 0.15], "kt": 0.8, "ior": 1.0},
                    {
                        "color": [1, 1, 1],
                        "unlit": True,
                        "textures": {"base_color": {"image": checker(16, 8)}},
                    },
                    {"color": [0.1, 0.12, 0.15], "kt": 0.8, "ior": 1.5},
                ],
                "lights": [KEY_LIGHT],
                "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
            },
            "settings": _cells(),
            "variants": [{}],
        },
    ),
    Topic(
        "visibility",
        VISIBILITY,
        "Painter's algorithm vs z-buffer, and cyclic overlap",
        "The painter's algorithm sorts whole polygons by depth and draws them back to front, "
        "each overwriting what is behind; the z-buffer keeps the nearest depth per pixel and "
        "draws in any order. These three bars overlap cyclically, each above the next at one "
        "end and below it at the other, so no order of whole bars is right: the painter draws "
        "one of the crossings wrong (it would have to split a bar), the z-buffer gets all "
        "three right, and so do the survey's other algorithms: Newell-Newell-Sancha and the "
        "BSP tree split a bar and paint, Warnock subdivides the screen, Watkins resolves each "
        "scan line's spans ([the algorithms](visibility.md)).",
        {
            "scene": {
                "meshes": cyclic_bars(),
                "materials": [
                    {"color": [0.9, 0.2, 0.2], "double_sided": True},
                    {"color": [0.2, 0.8, 0.2], "double_sided": True},
                    {"color": [0.2, 0.3, 0.9], "double_sided": True},
                ],
                "camera": {"eye": [0, 0, 4], "target": [0, 0, 0]},
            },
            "settings": _cells(samples=4),
            "preset": "visibility",
        },
    ),
]


# ---- the page ---------------------------------------------------------------------------------

INTRO = """\
# The classic pipeline, in pictures

This page follows the lecture the renderer was built from (scan conversion, shading, texture
mapping, visible-surface determination, in that order). Each topic has the request that shows
it, the JSON body of `POST /v1/compare` (one scene, one settings object, and the `variants` or
`preset` compared side by side; [the service](service.md)), and the contact sheet the renderer
made from that very request: `docs/make_lecture.py` holds the topics and writes this page and
every picture (`make lecture`). Captions under each cell name the settings that cell sets.

Any topic's request can be sent to a running service as it is:

```sh
U=http://127.0.0.1:8000
python docs/make_lecture.py --request t-junctions > t-junctions.json
curl --fail-with-body -X POST $U/v1/compare -H 'Content-Type: application/json' \\
  -d @t-junctions.json -o t-junctions.png
```
"""


def _compact(value: Any) -> str:
    return json.dumps(value, separators=(", ", ": "), ensure_ascii=False)


def format_request(request: dict[str, Any]) -> str:
    """The request as JSON: one member per line, each mesh, material and light on a line of
    its own (valid JSON, short enough to read)."""
    lines = ["{"]
    members = list(request.items())
    for i, (key, value) in enumerate(members):
        end = "," if i < len(members) - 1 else ""
        if key == "scene":
            lines.append('  "scene": {')
            scene = list(value.items())
            for j, (skey, svalue) in enumerate(scene):
                send = "," if j < len(scene) - 1 else ""
                if isinstance(svalue, list) and svalue:
                    lines.append(f'    "{skey}": [')
                    for k, item in enumerate(svalue):
                        lines.append(
                            f"      {_compact(item)}" + ("," if k < len(svalue) - 1 else "")
                        )
                    lines.append("    ]" + send)
                else:
                    lines.append(f'    "{skey}": {_compact(svalue)}{send}')
            lines.append("  }" + end)
        else:
            lines.append(f'  "{key}": {_compact(value)}{end}')
    lines.append("}")
    return "\n".join(lines)


def markdown() -> str:
    """The whole page (no rendering: the pictures are referenced by name)."""
    out = [INTRO]
    for part in PARTS:
        out.append(f"## {part}\n")
        for topic in (t for t in TOPICS if t.part == part):
            out.append(f"### {topic.title}\n")
            out.append(textwrap.fill(topic.text, 96, break_on_hyphens=False) + "\n")
            out.append("```json\n" + format_request(topic.request) + "\n```\n")
            out.append(f"![{topic.title}](lecture/{topic.slug}.png)\n")
    return "\n".join(out)


def render_topic(topic: Topic) -> bytes:
    """The PNG contact sheet of a topic's request, made as ``POST /v1/compare`` makes it."""
    from renderer.compare import render_sheet, resolve_variants, variant_settings
    from renderer.loading import load_scene_document
    from renderer.outputs import encode_png
    from renderer.settings import RenderSettings

    request = topic.request
    base = RenderSettings.model_validate(request.get("settings", {}), strict=True)
    chosen = resolve_variants(request.get("variants"), request.get("preset"))
    variants = variant_settings(base, chosen)
    scene = load_scene_document(request["scene"])
    return encode_png(render_sheet(scene, variants, request.get("columns")))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--request", metavar="SLUG", help="print one topic's request and exit")
    parser.add_argument("--markdown", action="store_true", help="print the page and exit")
    parser.add_argument("--only", metavar="SLUG", help="render only this topic's picture")
    args = parser.parse_args(argv)
    by_slug = {t.slug: t for t in TOPICS}
    if args.request:
        if args.request not in by_slug:
            parser.error(f"no topic {args.request!r}: one of {', '.join(by_slug)}")
        print(json.dumps(by_slug[args.request].request))
        return 0
    if args.markdown:
        print(markdown(), end="")
        return 0
    PICTURES.mkdir(parents=True, exist_ok=True)
    for topic in TOPICS:
        if args.only and topic.slug != args.only:
            continue
        data = render_topic(topic)
        (PICTURES / f"{topic.slug}.png").write_bytes(data)
        print(f"docs/lecture/{topic.slug}.png ({len(data) // 1024} KB)", file=sys.stderr)
    DOC.write_text(markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
