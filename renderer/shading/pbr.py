"""Which reflectance model draws each material (README "Reflectance"), and the frame-wide
choices that follow from it: the default tone mapping, whether the headlight shines and its
intensity.

``reflectance: "auto"`` draws glTF metallic-roughness materials with the PBR BRDF
(:mod:`renderer.shading.pbr_kernels`) and native materials, and materials with explicit Phong
terms (any key of ``Material.phong``), with Phong; ``phong``, ``blinn_phong`` and ``pbr`` force
one model for every material. Unlit materials stay unlit under every model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from renderer.scene.model import Material
from renderer.settings import RenderSettings

PBR_HEADLIGHT_LUX = math.pi
"""The headlight's illuminance when PBR materials are drawn: a white Lambertian surface facing
it has radiance π × 1 / π = 1, as under the Phong headlight of intensity 1."""


def uses_pbr(material: Material, reflectance: str) -> bool:
    """Whether ``material`` is drawn with the PBR BRDF under ``reflectance``."""
    if reflectance == "pbr":
        return True
    return reflectance == "auto" and material.metallic_roughness and not material.phong


def draws_pbr(materials: Sequence[Material], settings: RenderSettings) -> bool:
    """Whether any lit material of the frame is drawn with the PBR BRDF."""
    return any(uses_pbr(m, settings.reflectance) and not m.unlit for m in materials)


def wants_headlight(materials: Sequence[Material], settings: RenderSettings) -> bool:
    """``settings.headlight``, null resolved: on unless image-based light (any environment but
    ``"none"``, the built-in neutral one when unset) lights PBR materials of the frame."""
    if settings.headlight is not None:
        return settings.headlight
    return settings.environment == "none" or not draws_pbr(materials, settings)


def resolved_tone_mapping(materials: Sequence[Material], settings: RenderSettings) -> str:
    """``settings.tone_mapping``, ``auto`` resolved: ``khr_pbr_neutral`` when a PBR material
    is drawn, else ``none`` (Phong frames keep their bytes)."""
    if settings.tone_mapping != "auto":
        return settings.tone_mapping
    return "khr_pbr_neutral" if draws_pbr(materials, settings) else "none"
