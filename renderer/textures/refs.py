"""One call per material texture slot: decode (cached), transform, pick the filter, sample."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from renderer.scene.model import TextureRef
from renderer.textures.sampling import apply_texture_transform, filter_for_sampler, sample_texture
from renderer.textures.texture import TEXTURE_CACHE, TextureCache, decode_texture


def texcoord_of(ref: TextureRef) -> int:
    """The uv set a texture reads: KHR_texture_transform's ``texCoord`` overrides the ref's."""
    if ref.transform is not None and ref.transform.texcoord is not None:
        return int(ref.transform.texcoord)
    return int(ref.texcoord)


def sample_ref(
    ref: TextureRef,
    uv_sets: Sequence[np.ndarray],
    duv_dx_sets: Sequence[np.ndarray | None] | None,
    duv_dy_sets: Sequence[np.ndarray | None] | None,
    *,
    texture_filter: str,
    max_pixels: int,
    cache: TextureCache | None = TEXTURE_CACHE,
) -> np.ndarray:
    """Samples a material's texture reference at N pixels.

    Args:
        ref: the material's :class:`TextureRef` (image, sampler, texcoord, transform, srgb).
        uv_sets: the primitive's interpolated uv sets, each (N, 2) (index = texcoord; a missing
            set falls back to set 0).
        duv_dx_sets, duv_dy_sets: their screen-space derivatives, each (N, 2), or None.
        texture_filter: ``RenderSettings.texture_filter`` (see :func:`filter_for_sampler`).
        max_pixels: ``Limits.max_texture_pixels``.
    Returns:
        (N, 4) float32 linear RGBA.
    Raises:
        SceneError / LimitError naming ``ref.image.name`` for a bad or oversized image.
    """
    tex = decode_texture(ref.image, srgb=ref.srgb, max_pixels=max_pixels, cache=cache)
    k = texcoord_of(ref)
    k = k if k < len(uv_sets) else 0
    dx = duv_dx_sets[k] if duv_dx_sets is not None and k < len(duv_dx_sets) else None
    dy = duv_dy_sets[k] if duv_dy_sets is not None and k < len(duv_dy_sets) else None
    if dx is None or dy is None:
        dx = dy = None
    uv, dx, dy = apply_texture_transform(uv_sets[k], ref.transform, dx, dy)
    return sample_texture(
        tex,
        uv,
        dx,
        dy,
        filter=filter_for_sampler(ref.sampler, texture_filter),
        wrap_s=ref.sampler.wrap_s,
        wrap_t=ref.sampler.wrap_t,
    )
