"""Environment maps: an equirectangular (or cube-map) image of the radiance around the scene.

Direction convention (docs/textures.md, +Y up): the world direction d = (x, y, z), |d| = 1,
maps to u = 0.5 + atan2(x, −z) / 2π, v = acos(y) / π, with v = 0 the top row (straight up)
and u = 0.5 the image centre column, seen looking down −Z (the default camera's view).
u grows towards +X (to the right of a camera looking down −Z).

``rotation_deg`` = θ turns the environment about +Y by θ, counter-clockwise seen from above
(right-handed about +Y: +θ carries −Z towards −X): what a direction d saw at θ = 0 is seen
along R_y(θ) · d. Equivalently a lookup along d reads the image at u(d) + θ / 360.

Filtering: the map keeps a box-filtered mip pyramid (of the equirectangular image, wrapping
horizontally, clamped vertically). ``sample_environment`` reads level
lod = log2(max(1, W · θ_lobe / π)) with θ_lobe = PHONG_LOBE · roughness² the half-width of
the Phong lobe cos^n with the mapping's n = 2/roughness⁴ − 2 (cos^n θ = ½ at θ ≈ 0.83 r²): a mirror
(roughness 0) reads level 0, rougher surfaces read blurrier levels whose texels span the lobe.
Levels are blended linearly (trilinear). The pyramid is built in equirectangular space, so
near the poles the blur is narrower in angle than at the equator (documented limitation).
That is the Phong materials' reflection; PBR materials read GGX-prefiltered levels instead
(:mod:`renderer.shading.ibl`).

Built-in environments (:data:`BUILT_IN`, named by ``settings.BuiltInEnvironment``): the
``"neutral"`` studio, the default light of PBR materials (:func:`neutral_environment_image`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from renderer.scene.model import TextureImage
from renderer.textures.sampling import _trilinear
from renderer.textures.texture import (
    TEXTURE_CACHE,
    Texture,
    TextureCache,
    decode_settings_image,
    decode_texture,
)

if TYPE_CHECKING:
    from renderer.settings import EnvironmentSettings

PHONG_LOBE = 0.83
"""θ_lobe / roughness²: half-width (radians) of the cos^n lobe at half maximum, n = 2/r⁴ − 2."""
CUBE_FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
CHUNK = 1 << 17


@dataclass
class EnvironmentMap:
    """An equirectangular environment.

    Attributes:
        texture: the equirectangular image as a :class:`Texture` (linear RGBA, W × H, W = 2H
            usually; any size works), with its mip pyramid.
        rotation_deg: turn about +Y (see the module docstring for the sign).
    """

    texture: Texture
    rotation_deg: float = 0.0
    intensity: float = 1.0
    """The settings' ``intensity``: what the callers multiply the map's radiance by."""

    @classmethod
    def from_array(
        cls, rgb: np.ndarray, rotation_deg: float = 0.0, intensity: float = 1.0
    ) -> EnvironmentMap:
        """From an (H, W, 3 or 4) linear float array, row 0 the top (straight up)."""
        rgb = np.asarray(rgb, np.float32)
        rgba = np.ones(rgb.shape[:2] + (4,), np.float32)
        rgba[..., : min(3, rgb.shape[2])] = rgb[..., :3]
        return cls(Texture(rgba, name="environment"), float(rotation_deg), float(intensity))

    def turned(self, rotation_deg: float, intensity: float) -> EnvironmentMap:
        """The same map (the same texture and its cached tables) turned and scaled anew."""
        return EnvironmentMap(self.texture, float(rotation_deg), float(intensity))

    @property
    def width(self) -> int:
        return self.texture.width

    @property
    def height(self) -> int:
        return self.texture.height


def decode_environment(
    data: bytes | str,
    *,
    rotation_deg: float = 0.0,
    max_pixels: int,
    name: str = "settings.environment.image",
    cache: TextureCache | None = TEXTURE_CACHE,
) -> EnvironmentMap:
    """An :class:`EnvironmentMap` from encoded bytes or base64 text (PNG, JPEG, EXR, HDR).

    PNG and JPEG are taken as sRGB-encoded; EXR and HDR are linear. Decoded maps are cached
    (with their pyramids) like textures.

    Raises:
        SettingsError (loc ``["settings", "environment", "image"]``): base64 that is not.
        SceneError / LimitError (loc = ``name``): not an image, corrupt, too many pixels.
    """
    if isinstance(data, str):
        tex = decode_settings_image(data, name, srgb=True, max_pixels=max_pixels, cache=cache)
    else:
        image = TextureImage(data, name)
        tex = decode_texture(image, srgb=True, max_pixels=max_pixels, cache=cache)
    return EnvironmentMap(tex, float(rotation_deg))


def environment_from_settings(
    settings_environment: EnvironmentSettings | str | None,
    *,
    max_pixels: int,
    cache: TextureCache | None = TEXTURE_CACHE,
) -> EnvironmentMap | None:
    """From ``RenderSettings.environment``: an ``image`` (base64) or a built-in ``name``, with
    its ``rotation_deg`` and ``intensity``; None for ``"none"`` and for unset (the caller picks
    the default, :func:`default_environment`, where PBR materials are drawn)."""
    if settings_environment is None or isinstance(settings_environment, str):
        return None
    if settings_environment.name is not None:
        return built_in_environment(settings_environment.name).turned(
            settings_environment.rotation_deg, settings_environment.intensity
        )
    env = decode_environment(
        settings_environment.image,
        rotation_deg=settings_environment.rotation_deg,
        max_pixels=max_pixels,
        cache=cache,
    )
    env.intensity = float(settings_environment.intensity)
    return env


# --- built-in environments -------------------------------------------------------------------

NEUTRAL_WIDTH = 512
"""The neutral environment's equirectangular width (height: half of it)."""


def _smooth_box(x: np.ndarray, half: float, soft: float) -> np.ndarray:
    """1 inside |x| < half − soft, 0 beyond half + soft, a smoothstep between (radians)."""
    t = np.clip((np.abs(x) - (half - soft)) / (2.0 * soft), 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)


NEUTRAL_SOFTBOXES = (
    # azimuth (0: +Z, 90: +X, as the camera's), elevation, half width, half height (degrees),
    # radiance
    (40.0, 20.0, 18.0, 25.0, 6.0),  # key, front right
    (-70.0, 10.0, 15.0, 20.0, 2.0),  # fill, left
    (180.0, 30.0, 30.0, 10.0, 4.0),  # rim, behind
)
"""The neutral environment's soft area lights (rectangles in azimuth × elevation)."""


def neutral_environment_image(width: int = NEUTRAL_WIDTH) -> np.ndarray:
    """The built-in ``"neutral"`` environment: a grey studio, (width/2, width, 3) float32
    linear radiance, row 0 straight up. Deterministic (a formula of the direction):

    - walls: 0.45 at the horizon to 0.30 straight up; floor: 0.12 at the horizon to 0.08
      straight down, the two blended over ±3° of elevation;
    - a soft top light: + 3 within 20° of +Y, fading to 0 at 32°;
    - three softboxes (:data:`NEUTRAL_SOFTBOXES`, edges softened over ±4°): a key light
      front right (radiance 6), a fill on the left (2) and a rim light behind (4).

    Grey everywhere (R = G = B), so it tints no material.
    """
    height = max(1, width // 2)
    jj, ii = np.mgrid[0:height, 0:width]
    uv = np.stack([(ii.ravel() + 0.5) / width, (jj.ravel() + 0.5) / height], axis=1)
    d = equirect_to_direction(uv)
    y = d[:, 1]
    elevation = np.arcsin(np.clip(y, -1.0, 1.0))
    azimuth = np.arctan2(d[:, 0], d[:, 2])
    walls = 0.45 + (0.30 - 0.45) * np.clip(y, 0.0, 1.0)
    floor = 0.12 + (0.08 - 0.12) * np.clip(-y, 0.0, 1.0)
    t = np.clip((elevation + np.radians(3.0)) / np.radians(6.0), 0.0, 1.0)
    radiance = floor + (walls - floor) * (t * t * (3.0 - 2.0 * t))
    polar = np.arccos(np.clip(y, -1.0, 1.0))
    radiance += 3.0 * _smooth_box(polar, np.radians(26.0), np.radians(6.0))
    soft = np.radians(4.0)
    for az, el, half_w, half_h, value in NEUTRAL_SOFTBOXES:
        da = np.angle(np.exp(1j * (azimuth - np.radians(az))))  # wrapped to (−π, π]
        box = _smooth_box(da, np.radians(half_w), soft) * _smooth_box(
            elevation - np.radians(el), np.radians(half_h), soft
        )
        radiance += value * box
    rgb = np.repeat(radiance.astype(np.float32)[:, None], 3, axis=1)
    return rgb.reshape(height, width, 3)


_BUILT_IN: dict[str, EnvironmentMap] = {}
_BUILT_IN_LOCK = threading.Lock()
BUILT_IN = {"neutral": neutral_environment_image}
"""The built-in environments' images by name (settings.BuiltInEnvironment lists the names)."""


def built_in_environment(name: str) -> EnvironmentMap:
    """The built-in environment ``name`` (rotation 0, intensity 1), made once per process,
    with its image-based-lighting tables (they are kept with its texture)."""
    env = _BUILT_IN.get(name)
    if env is None:
        with _BUILT_IN_LOCK:
            env = _BUILT_IN.get(name)
            if env is None:
                env = EnvironmentMap.from_array(BUILT_IN[name]())
                env.texture.name = f"environment {name}"
                _BUILT_IN[name] = env
    return env


def default_environment() -> EnvironmentMap:
    """The environment lighting PBR materials when the settings give none: ``"neutral"``."""
    return built_in_environment("neutral")


def direction_to_equirect(directions: np.ndarray, rotation_deg: float = 0.0) -> np.ndarray:
    """(N, 3) directions (need not be unit) → (N, 2) float32 (u, v) (docs/textures.md), rotated.

    Zero or non-finite directions map to straight up's row, u = 0.5.
    """
    d = np.asarray(directions, np.float32)
    if d.ndim != 2 or d.shape[1] != 3:
        raise ValueError(f"directions must be (N, 3), got {d.shape}")
    if not np.isfinite(d).all():
        d = np.where(np.isfinite(d), d, np.float32(0.0))
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    norm = np.sqrt(x * x + y * y + z * z)
    safe = norm > 0
    cos_polar = np.where(safe, y / np.where(safe, norm, np.float32(1.0)), np.float32(1.0))
    uv = np.empty((d.shape[0], 2), np.float32)
    turn = np.float32(rotation_deg / 360.0)
    uv[:, 0] = np.arctan2(x, -z) * np.float32(1.0 / (2.0 * np.pi)) + (np.float32(0.5) + turn)
    uv[:, 1] = np.arccos(np.clip(cos_polar, -1.0, 1.0)) * np.float32(1.0 / np.pi)
    return uv


def equirect_to_direction(uv: np.ndarray) -> np.ndarray:
    """The inverse of :func:`direction_to_equirect` at rotation 0: (N, 2) → (N, 3) unit."""
    uv = np.asarray(uv, np.float64)
    phi = (uv[:, 0] - 0.5) * 2.0 * np.pi
    theta = uv[:, 1] * np.pi
    s = np.sin(theta)
    return np.stack([s * np.sin(phi), np.cos(theta), -s * np.cos(phi)], axis=1)


def roughness_lod(env: EnvironmentMap, roughness: np.ndarray | float, n: int) -> np.ndarray:
    """(n,) float32 mip level for each roughness (see the module docstring)."""
    r = np.broadcast_to(np.asarray(roughness, np.float32), (n,))
    r = np.clip(np.where(np.isfinite(r), r, 1.0), 0.0, 1.0)
    lobe = np.float32(PHONG_LOBE) * r * r
    texels = np.float32(env.width / np.pi) * lobe
    return np.log2(np.maximum(texels, np.float32(1.0))).astype(np.float32)


def sample_environment(
    env: EnvironmentMap,
    directions: np.ndarray,
    roughness: np.ndarray | float = 0.0,
    intensity: float = 1.0,
) -> np.ndarray:
    """Radiance arriving from ``directions``, blurred for rough surfaces.

    Args:
        env: the map.
        directions: (N, 3) world directions (e.g. reflected view rays), any length.
        roughness: (N,) or scalar in [0, 1] (0: mirror, level 0).
        intensity: multiplies the result.
    Returns:
        (N, 3) float32 linear RGB.
    """
    d = np.asarray(directions)
    n = d.shape[0]
    lod = roughness_lod(env, roughness, n)
    out = np.empty((n, 3), np.float32)
    pyr = env.texture.pyramid
    for start in range(0, n, CHUNK):
        sl = slice(start, min(start + CHUNK, n))
        uv = direction_to_equirect(d[sl], env.rotation_deg)
        rgba = _trilinear(pyr, lod[sl], uv[:, 0], uv[:, 1], "repeat", "clamp_to_edge")
        out[sl] = rgba[:, :3]
    if intensity != 1.0:
        out *= np.float32(intensity)
    return out


def environment_background(
    env: EnvironmentMap, directions: np.ndarray, intensity: float = 1.0
) -> np.ndarray:
    """(N, 3) float32 background radiance along camera ray ``directions`` (level 0, bilinear)."""
    return sample_environment(env, directions, 0.0, intensity)


# --- cube maps -------------------------------------------------------------------------------


def cube_face_coords(directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GL cube-map face selection: (N, 3) → (face index 0..5 in +X, −X, +Y, −Y, +Z, −Z order,
    s, t in [0, 1]), with s to the right and t down the face image (row 0 at t = 0), per the
    OpenGL table: +X (−z, −y), −X (+z, −y), +Y (+x, +z), −Y (+x, −z), +Z (+x, −y), −Z (−x, −y)
    for (sc, tc), s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2."""
    d = np.asarray(directions, np.float64)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    use_x = (ax >= ay) & (ax >= az)
    use_y = ~use_x & (ay >= az)
    face = np.where(use_x, np.where(x >= 0, 0, 1), np.where(use_y, np.where(y >= 0, 2, 3),
                    np.where(z >= 0, 4, 5)))  # fmt: skip
    sc_table = [(-z), (z), (x), (x), (x), (-x)]
    tc_table = [(-y), (-y), (z), (-z), (-y), (-y)]
    ma = np.where(use_x, ax, np.where(use_y, ay, az))
    ma = np.where(ma > 0, ma, 1.0)
    sc = np.choose(face, sc_table)
    tc = np.choose(face, tc_table)
    return face.astype(np.int64), (sc / ma + 1.0) * 0.5, (tc / ma + 1.0) * 0.5


def cube_map_lookup(faces: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Bilinear lookup in 6 square faces (6, S, S, C) (clamped within each face) → (N, C)."""
    faces = np.asarray(faces, np.float32)
    size = faces.shape[1]
    face, s, t = cube_face_coords(directions)
    x = np.clip(s * size - 0.5, 0.0, size - 1.0)
    y = np.clip(t * size - 0.5, 0.0, size - 1.0)
    x0 = np.minimum(np.floor(x), size - 2 if size > 1 else 0).astype(np.int64)
    y0 = np.minimum(np.floor(y), size - 2 if size > 1 else 0).astype(np.int64)
    fx = (x - x0)[:, None].astype(np.float32)
    fy = (y - y0)[:, None].astype(np.float32)
    x1 = np.minimum(x0 + 1, size - 1)
    y1 = np.minimum(y0 + 1, size - 1)
    flat = faces.reshape(-1, faces.shape[3])
    base = face * size * size

    def at(yy, xx):
        return np.take(flat, base + yy * size + xx, axis=0)

    top = at(y0, x0) * (1 - fx) + at(y0, x1) * fx
    bottom = at(y1, x0) * (1 - fx) + at(y1, x1) * fx
    return top * (1 - fy) + bottom * fy


def environment_from_cube_faces(
    faces: np.ndarray, rotation_deg: float = 0.0, width: int | None = None
) -> EnvironmentMap:
    """An :class:`EnvironmentMap` from 6 linear cube faces (6, S, S, 3|4), order +X, −X, +Y,
    −Y, +Z, −Z, each image with row 0 at the top (GL's t = 0). Resampled once (bilinear) to an
    equirectangular image of ``width`` = 4S (default) × width/2 texels."""
    faces = np.asarray(faces, np.float32)
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2]:
        raise ValueError(f"cube faces must be (6, S, S, C), got {faces.shape}")
    w = int(width or 4 * faces.shape[1])
    h = max(1, w // 2)
    jj, ii = np.mgrid[0:h, 0:w]
    uv = np.stack([(ii.ravel() + 0.5) / w, (jj.ravel() + 0.5) / h], axis=1)
    rgb = cube_map_lookup(faces, equirect_to_direction(uv)).reshape(h, w, -1)
    return EnvironmentMap.from_array(rgb, rotation_deg)
