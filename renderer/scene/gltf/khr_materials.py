"""The KHR_materials_* extensions layered on a glTF material: transmission with volume
(:class:`renderer.scene.model.Transmission`)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from renderer.errors import SceneError
from renderer.scene.gltf._json import child, get_number, get_numbers, get_object
from renderer.scene.model import Material, TextureRef, Transmission

TRANSMISSION = "KHR_materials_transmission"
VOLUME = "KHR_materials_volume"
IOR = "KHR_materials_ior"
MATERIAL_EXTENSIONS = (TRANSMISSION, VOLUME)
"""The material extensions this module reads (what ``extensionsRequired`` may name)."""

TextureReader = Callable[[dict, str, bool, str | None], TextureRef | None]
"""The material builder's textureInfo reader: (info, its glTF path, sRGB?, scale key)."""


def apply_transmission(
    material: Material, extensions: dict, eloc: str, texture_ref: TextureReader
) -> None:
    """KHR_materials_transmission (+ _volume, + _ior for the refraction) of the material whose
    ``extensions`` object lies at ``eloc``: sets ``material.gltf_transmission``, its
    ``transmission`` / ``thickness`` textures and K_T of its factors (``transmission``).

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
    info = get_object(ext, "transmissionTexture", tloc)
    if info is not None:
        ref = texture_ref(info, child(tloc, "transmissionTexture"), False, None)
        if ref is not None:
            material.textures["transmission"] = ref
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
        info = get_object(volume, "thicknessTexture", vloc)
        if info is not None:
            ref = texture_ref(info, child(vloc, "thicknessTexture"), False, None)
            if ref is not None:
                material.textures["thickness"] = ref
    ior = get_object(extensions, IOR, eloc)
    if ior is not None:
        iloc = child(eloc, IOR)
        value = get_number(ior, "ior", iloc, 1.5, minimum=0.0)
        if 0.0 < value < 1.0:
            raise SceneError(child(iloc, "ior"), f"{value} is neither ≥ 1 nor 0")
        if value == 0.0:  # KHR_materials_ior: ∞, a perfect mirror, which transmits nothing
            result.factor = 0.0
        else:
            result.ior = value
    material.gltf_transmission = result
    rgb = np.asarray(material.base_color[:3], np.float32)
    material.transmission = (
        result.factor * (1.0 - material.metallic) * rgb * result.attenuation(result.thickness)
    ).astype(np.float32)
