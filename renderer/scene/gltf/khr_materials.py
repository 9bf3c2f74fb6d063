"""The KHR_materials_* extensions layered on a glTF material: transmission with volume
(:class:`renderer.scene.model.Transmission`), clearcoat and sheen
(:class:`~renderer.scene.model.Clearcoat`, :class:`~renderer.scene.model.Sheen`)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from renderer.scene.gltf._json import child, get_number, get_numbers, get_object
from renderer.scene.model import Clearcoat, Material, Sheen, TextureRef, Transmission

TRANSMISSION = "KHR_materials_transmission"
VOLUME = "KHR_materials_volume"
CLEARCOAT = "KHR_materials_clearcoat"
SHEEN = "KHR_materials_sheen"
MATERIAL_EXTENSIONS = (TRANSMISSION, VOLUME, CLEARCOAT, SHEEN)
"""The material extensions this module reads (what ``extensionsRequired`` may name)."""

TextureReader = Callable[[dict, str, bool, str | None], TextureRef | None]
"""The material builder's textureInfo reader: (info, its glTF path, sRGB?, scale key)."""


def apply_transmission(
    material: Material, extensions: dict, eloc: str, texture_ref: TextureReader
) -> None:
    """KHR_materials_transmission (+ _volume; ``material.ior``, KHR_materials_ior, bends the
    rays of a volume) of the material whose ``extensions`` object lies at ``eloc``: sets
    ``material.gltf_transmission``, its ``transmission`` / ``thickness`` textures and K_T of
    its factors (``material.transmission``).

    A volume without transmission changes nothing we draw (the spec's volume only attenuates
    transmitted light) and is ignored.
    """
    ext = get_object(extensions, TRANSMISSION, eloc)
    if ext is None:
        return
    tloc = child(eloc, TRANSMISSION)
    result = Transmission(
        factor=get_number(ext, "transmissionFactor", tloc, 0.0, minimum=0.0, maximum=1.0)
    )
    _texture(material, "transmission", ext, "transmissionTexture", tloc, texture_ref)
    volume = get_object(extensions, VOLUME, eloc)
    if volume is not None:
        vloc = child(eloc, VOLUME)
        result.thickness = get_number(volume, "thicknessFactor", vloc, 0.0, minimum=0.0)
        distance = get_number(volume, "attenuationDistance", vloc, math.inf, exclusive_minimum=0)
        result.attenuation_distance = distance
        result.attenuation_color = np.array(
            get_numbers(volume, "attenuationColor", vloc, 3, [1.0] * 3, minimum=0.0, maximum=1.0),
            np.float32,
        )
        _texture(material, "thickness", volume, "thicknessTexture", vloc, texture_ref)
    if material.ior == 0.0:  # KHR_materials_ior: ∞, a perfect mirror, which transmits nothing
        result.factor = 0.0
    material.gltf_transmission = result
    rgb = np.asarray(material.base_color[:3], np.float32)
    material.transmission = (
        result.factor * (1.0 - material.metallic) * rgb * result.attenuation(result.thickness)
    ).astype(np.float32)


def _texture(
    material: Material,
    slot: str,
    ext: dict,
    key: str,
    loc: str,
    texture_ref: TextureReader,
    *,
    srgb: bool = False,
    scale_key: str | None = None,
) -> None:
    """``ext[key]`` (a textureInfo at ``loc``), if given, as ``material.textures[slot]``."""
    info = get_object(ext, key, loc)
    if info is not None:
        ref = texture_ref(info, child(loc, key), srgb, scale_key)
        if ref is not None:
            material.textures[slot] = ref


def apply_clearcoat_and_sheen(
    material: Material, extensions: dict, eloc: str, texture_ref: TextureReader
) -> None:
    """KHR_materials_clearcoat and KHR_materials_sheen of the material whose ``extensions``
    lie at ``eloc``: ``material.clearcoat`` / ``material.sheen`` and their textures (a
    clearcoat factor of 0 or a black sheen colour disables the layer: None)."""
    coat = get_object(extensions, CLEARCOAT, eloc)
    if coat is not None:
        cloc = child(eloc, CLEARCOAT)
        factor = get_number(coat, "clearcoatFactor", cloc, 0.0, minimum=0.0, maximum=1.0)
        roughness = get_number(
            coat, "clearcoatRoughnessFactor", cloc, 0.0, minimum=0.0, maximum=1.0
        )
        for slot, key, scale in (
            ("clearcoat", "clearcoatTexture", None),
            ("clearcoat_roughness", "clearcoatRoughnessTexture", None),
            ("clearcoat_normal", "clearcoatNormalTexture", "scale"),
        ):
            _texture(material, slot, coat, key, cloc, texture_ref, scale_key=scale)
        if factor > 0.0:
            material.clearcoat = Clearcoat(factor=factor, roughness=roughness)
    sheen = get_object(extensions, SHEEN, eloc)
    if sheen is not None:
        sloc = child(eloc, SHEEN)
        color = get_numbers(sheen, "sheenColorFactor", sloc, 3, [0.0] * 3, minimum=0.0, maximum=1.0)
        roughness = get_number(sheen, "sheenRoughnessFactor", sloc, 0.0, minimum=0.0, maximum=1.0)
        _texture(material, "sheen_color", sheen, "sheenColorTexture", sloc, texture_ref, srgb=True)
        _texture(material, "sheen_roughness", sheen, "sheenRoughnessTexture", sloc, texture_ref)
        if any(c > 0.0 for c in color):
            material.sheen = Sheen(color=np.array(color, np.float32), roughness=roughness)
