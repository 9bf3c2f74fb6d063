"""The glTF metallic-roughness → Phong mapping (README): the one definition every caller uses.

K_D = base × (1 − metallic), K_A = K_D, K_S = 0.04 (1 − metallic) + base × metallic,
n = 2 / r⁴ − 2 with r = max(roughness, 0.05), K_E = emissive. An explicit Phong term (a
material's ``phong`` overrides: ``ka``, ``kd``, ``ks``, ``ke``, ``shininess``) replaces its term;
an overridden ``kd`` also becomes ``ka`` unless ``ka`` is given too.

Each term is its own function so that vectorized callers compute only the terms no override
replaces; they work on scalars and on arrays alike (numpy broadcasting).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

DIELECTRIC_SPECULAR = 0.04
"""K_S of a non-metal (glTF's F0 = 0.04)."""
MIN_ROUGHNESS = 0.05
"""Roughness is clamped here before the exponent: n(0.05) = 2 / 0.05⁴ − 2 ≈ 320 000."""
PHONG_COLOURS = ("ka", "kd", "ks", "ke")
"""The colour terms (3 numbers each); ``shininess`` is the one scalar."""
PHONG_TERMS = (*PHONG_COLOURS, "shininess")

Value = np.ndarray | float


def diffuse(base_rgb: Value, metallic: Value) -> Value:
    """K_D (and K_A) = base × (1 − metallic)."""
    return base_rgb * (1.0 - metallic)


def specular(base_rgb: Value, metallic: Value) -> Value:
    """K_S = 0.04 (1 − metallic) + base × metallic."""
    return DIELECTRIC_SPECULAR * (1.0 - metallic) + base_rgb * metallic


def shininess(roughness: Value) -> Value:
    """The Phong exponent n = 2 / max(roughness, 0.05)⁴ − 2."""
    return 2.0 / np.maximum(roughness, MIN_ROUGHNESS) ** 4 - 2.0


def roughness_for_shininess(n: Value) -> Value:
    """The inverse of :func:`shininess`: r = (2 / (n + 2))^¼ (n < 0 read as 0)."""
    return (2.0 / (np.maximum(n, 0.0) + 2.0)) ** 0.25


def phong_terms(
    base_rgb: np.ndarray,
    metallic: float,
    roughness: float,
    emissive: np.ndarray,
    overrides: Mapping[str, np.ndarray | float] | None = None,
) -> dict[str, np.ndarray | float]:
    """The constant Phong terms of one material: ``ka, kd, ks, ke`` (3,) float32, ``shininess``.

    Args:
        base_rgb: (3,) base colour factor. metallic, roughness: the factors.
        emissive: (3,) K_E unless overridden.
        overrides: explicit terms by name (colours as (3,), shininess as a number).
    """
    base = np.asarray(base_rgb, np.float32)
    kd = diffuse(base, float(metallic))
    terms: dict[str, np.ndarray | float] = {
        "kd": kd,
        "ka": kd,
        "ks": np.asarray(specular(base, float(metallic)), np.float32),
        "shininess": float(shininess(float(roughness))),
        "ke": np.asarray(emissive, np.float32),
    }
    overrides = overrides or {}
    for key, value in overrides.items():
        terms[key] = value if key == "shininess" else np.asarray(value, np.float32)
    if "kd" in overrides and "ka" not in overrides:
        terms["ka"] = terms["kd"]
    return terms
