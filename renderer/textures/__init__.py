"""Texture mapping at the array level (issue 3): decoding, mip pyramids, summed-area tables,
filtered sampling and glTF sampler/transform handling.

The shading stage calls :func:`decode_texture` once per texture reference (cached) and
:func:`sample_texture` once per texture per frame (or tile) with flat (N, 2) arrays.
"""

from renderer.textures.images import (
    decode_image_rgba,
    decode_radiance_hdr,
    sniff_format,
    srgb_to_linear,
)
from renderer.textures.refs import sample_ref, texcoord_of
from renderer.textures.sampling import (
    FILTERS,
    WRAP_MODES,
    apply_texture_transform,
    filter_for_sampler,
    sample_texture,
    texture_lod,
    wrap_texel_index,
)
from renderer.textures.texture import (
    TEXTURE_CACHE,
    MipPyramid,
    SummedAreaTable,
    Texture,
    TextureCache,
    build_pyramid,
    build_sat,
    decode_texture,
    downsample_box,
    texture_key,
)

__all__ = [
    "FILTERS",
    "TEXTURE_CACHE",
    "WRAP_MODES",
    "MipPyramid",
    "SummedAreaTable",
    "Texture",
    "TextureCache",
    "apply_texture_transform",
    "build_pyramid",
    "build_sat",
    "decode_image_rgba",
    "decode_radiance_hdr",
    "decode_texture",
    "downsample_box",
    "filter_for_sampler",
    "sample_ref",
    "sample_texture",
    "sniff_format",
    "srgb_to_linear",
    "texcoord_of",
    "texture_key",
    "texture_lod",
    "wrap_texel_index",
]
