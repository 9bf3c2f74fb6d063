"""Non-photorealistic shading modes: toon shading and hatching (issue 11).

Both read the light's intensity at each pixel, t = the largest channel of the diffuse light sum
Σ_i max(N·L_i, 0) S_i I_i clamped to [0, 1] (so one white light of intensity 1 gives t = N·L),
and turn it into a tone instead of a shade:

- ``toon``: t through a 1-D ramp of R colours (dark to light), texel b = min(⌊t R⌋, R − 1);
  I = K_E + K_A I_AL + K_D ramp[b] (+ K_S where the specular sum reaches 0.5 when
  ``toon.specular``). The built-in ramp has ``toon.bands`` grey tones (k + 0.5) / bands;
  ``toon.ramp`` uploads one (an image's middle row, sRGB-decoded).
- ``hatching``: a tonal art map (Praun et al. 2001): T images of strokes, lightest first,
  sampled in the surface's own uv (set 0, times ``hatching.scale``, so strokes stay on the
  object), blended between the two tones around p = (1 − t)(T − 1); I = base × that.
  The built-in map is :func:`builtin_tonal_art_map`; ``hatching.tones`` uploads one.

Unlit materials take their base colour, as in every lit mode.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, get_args

import numpy as np

from renderer.kernels import kernel_input
from renderer.settings import Shading
from renderer.shading import npr_kernels
from renderer.shading.materials import SurfaceTerms
from renderer.shading.modes import SHADING_MODES, ChunkPixels, Shaded, ShadingMode
from renderer.textures.sampling import sample_texture
from renderer.textures.texture import Texture, decode_settings_image

if TYPE_CHECKING:
    from renderer.shading.shader import FrameShading


def builtin_ramp(bands: int) -> np.ndarray:
    """(bands, 3) float32: grey tone (k + 0.5) / bands for band k."""
    tone = (np.arange(bands, dtype=np.float32) + np.float32(0.5)) / np.float32(bands)
    return np.ascontiguousarray(np.repeat(tone[:, None], 3, axis=1))


def ramp_from_texture(tex: Texture) -> np.ndarray:
    """(W, 3) float32 linear colours of a ramp image's middle row, left (dark) to right."""
    row = tex.levels[0][tex.height // 2]
    return np.ascontiguousarray(row[:, :3], np.float32)


TAM_TONES = 6
TAM_SIZE = 64
"""The built-in tonal art map: six 64 × 64 tones."""


@lru_cache(maxsize=1)
def builtin_tonal_art_map() -> tuple[Texture, ...]:
    """The built-in tonal art map, deterministic: six 64 × 64 tones, white paper (1.0) with
    ink strokes (0.08) one texel wide. Tone 0 is blank; each darker tone keeps every stroke of
    the lighter ones (the map's nesting property) and adds a family: horizontal strokes every
    8 texels, then every 4, then vertical every 8, then every 4, then both diagonals every 8.
    """
    y, x = np.indices((TAM_SIZE, TAM_SIZE))
    families = [
        y % 8 == 0,
        y % 4 == 2,
        x % 8 == 0,
        x % 4 == 2,
        ((x + y) % 8 == 4) | ((x - y) % 8 == 4),
    ]
    ink = np.zeros((TAM_SIZE, TAM_SIZE), bool)
    tones = []
    for k in range(TAM_TONES):
        if k:
            ink |= families[k - 1]
        grey = np.where(ink, np.float32(0.08), np.float32(1.0)).astype(np.float32)
        rgba = np.ones((TAM_SIZE, TAM_SIZE, 4), np.float32)
        rgba[..., :3] = grey[..., None]
        tones.append(Texture(rgba, name=f"built-in tonal art map tone {k}"))
    return tuple(tones)


class ToonMode(ShadingMode):
    """N·L through a 1-D ramp (``settings.toon``)."""

    name = "toon"
    lit = True

    def __init__(self, frame: FrameShading):
        super().__init__(frame)
        toon = frame.settings.toon
        if toon.ramp is None:
            self.ramp = builtin_ramp(toon.bands)
        else:
            tex = decode_settings_image(
                toon.ramp, "settings.toon.ramp", srgb=True, max_pixels=frame.maps.max_texture_pixels
            )
            self.ramp = ramp_from_texture(tex)

    def shade(self, px: ChunkPixels) -> Shaded:
        f, terms, normals = self.frame, px.terms, px.normals
        points = px.lerp(f.positions)
        sums = f.light(points, normals, terms.shininess)
        k = px.slot.shape[0]
        rgb = np.empty((3, k), np.float32)
        colour = [kernel_input(np.broadcast_to(a, (3, k)), np.float32) for a in terms_rgb(terms)]
        npr_kernels.toon_kernel(
            kernel_input(sums.diffuse, np.float32),
            kernel_input(sums.specular, np.float32),
            *colour,
            kernel_input(np.broadcast_to(terms.unlit, (k,)), np.bool_),
            kernel_input(f.ambient, np.float32),
            kernel_input(self.ramp, np.float32),
            bool(f.settings.toon.specular),
            rgb,
        )
        return rgb, terms.alpha, normals


def terms_rgb(terms: SurfaceTerms) -> tuple[np.ndarray, ...]:
    """K_E, K_A, K_D, K_S and the base colour's RGB, each (3, K)."""
    return terms.ke, terms.ka, terms.kd, terms.ks, terms.base[:3]


class HatchingMode(ShadingMode):
    """Tonal art maps chosen by the light's intensity, in the surface's uv
    (``settings.hatching``)."""

    name = "hatching"
    lit = True
    needs_derivatives = True

    def __init__(self, frame: FrameShading):
        super().__init__(frame)
        hatching = frame.settings.hatching
        if hatching.tones is None:
            self.tones = builtin_tonal_art_map()
        else:
            self.tones = tuple(
                decode_settings_image(
                    text,
                    f"settings.hatching.tones.{i}",
                    srgb=True,
                    max_pixels=frame.maps.max_texture_pixels,
                )
                for i, text in enumerate(hatching.tones)
            )
        self.uv = np.ascontiguousarray(frame.geometry.uvs[0].T, np.float32)  # (2, V)

    def shade(self, px: ChunkPixels) -> Shaded:
        f, terms, normals = self.frame, px.terms, px.normals
        points = px.lerp(f.positions)
        sums = f.light(points, normals, terms.shininess)
        k = px.slot.shape[0]
        scale = np.float32(f.settings.hatching.scale)
        uv = px.lerp(self.uv, pixel_major=True).T * scale  # (K, 2)
        dx = dy = None
        if px.vis.dbary_dx is not None and px.vis.dbary_dy is not None:
            dx, dy = px.lerp.derivatives(self.uv, pixel_major=True)
            dx, dy = dx.T * scale, dy.T * scale
        lower = np.empty(k, np.int32)
        weight = np.empty(k, np.float32)
        npr_kernels.hatching_tones_kernel(
            kernel_input(sums.diffuse, np.float32), len(self.tones), lower, weight
        )
        hatch = np.zeros((3, k), np.float32)
        for tone, tex in enumerate(self.tones):  # per tone (at most 16), never per pixel
            below = np.flatnonzero(lower == tone)
            above = np.flatnonzero(lower == tone - 1)
            pixels = np.concatenate([below, above])
            if pixels.size == 0:
                continue
            share = np.concatenate([1.0 - weight[below], weight[above]]).astype(np.float32)
            samples = sample_texture(
                tex,
                uv[pixels],
                None if dx is None else dx[pixels],
                None if dy is None else dy[pixels],
                filter="trilinear",
            )
            npr_kernels.accumulate_tone_kernel(
                kernel_input(pixels, np.int64),
                kernel_input(samples, np.float32),
                kernel_input(share, np.float32),
                hatch,
            )
        rgb = np.where(terms.unlit, terms.base[:3], terms.base[:3] * hatch).astype(np.float32)
        return rgb, terms.alpha, normals


SHADING_MODES.update({mode.name: mode for mode in (ToonMode, HatchingMode)})
assert set(SHADING_MODES) == set(get_args(Shading)), "a Shading value without a mode"
